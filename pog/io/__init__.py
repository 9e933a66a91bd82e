"""Files in and out: model files, source locations in them, the shipped examples, and the
one atomic file writer that every output of pog and hewl goes through."""

from .files import atomic_write, atomic_path

__all__ = ["atomic_write", "atomic_path"]
