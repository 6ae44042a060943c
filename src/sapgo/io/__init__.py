"""Project files, tables, reports and atomic output."""

from .atomic import write_outputs
from .tables import Table, read_table

__all__ = ["Table", "read_table", "write_outputs"]
