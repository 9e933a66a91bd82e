"""Export of POG models: LaTeX for papers, JSON for tools, plain text, and numeric LTI.

* :func:`to_latex` — the model in block-matrix form with a table of symbols
  (:mod:`pog.export.latex`);
* :func:`to_json` / :func:`model_from_json` — JSON-ready data and back
  (:mod:`pog.export.jsonfmt`);
* :func:`to_text` — a human-readable listing (:mod:`pog.export.text`);
* :func:`to_tikz` — the POG block diagram as a TikZ picture (:mod:`pog.export.tikz`);
* :func:`to_fmu` — an FMI 2.0 unit (Model Exchange, Co-Simulation) on pog's generated C
  code (:mod:`pog.export.fmu`; it compiles the model);
* :func:`to_scipy` / :func:`to_control` — ``ẋ = L⁻¹A x + L⁻¹B u``, ``y = C x + D u`` with
  numbers, as ``scipy.signal.StateSpace`` or python-control (:mod:`pog.export.lti`).

All of them but :func:`to_fmu` read the symbolic layer (:class:`pog.Model`) only.
"""

from .fmu import to_fmu
from .jsonfmt import model_from_json, to_json
from .latex import latex_expression, to_latex
from .lti import NumericMatrices, OptionalDependencyError, numeric_matrices, to_control, to_scipy
from .text import to_text
from .tikz import to_tikz

__all__ = ["to_latex", "latex_expression", "to_json", "to_text", "to_tikz", "to_scipy",
           "to_control", "to_fmu", "model_from_json", "numeric_matrices", "NumericMatrices",
           "OptionalDependencyError"]
