"""Project files, tables, reports and atomic output."""

__all__ = ["Table", "read_table", "write_outputs"]


def __getattr__(name: str):
    # Lazy, so that the command line starts without importing NumPy.
    if name == "write_outputs":
        from .atomic import write_outputs
        return write_outputs
    if name in ("Table", "read_table"):
        from . import tables
        return getattr(tables, name)
    raise AttributeError(f"module 'sapgo.io' has no attribute {name!r}")
