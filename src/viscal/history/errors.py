"""The history's one error type, in a module of its own so that the schema's checks and the
store (which imports SQLAlchemy only when it opens a database) both raise it without
importing each other."""

from __future__ import annotations

from viscal.errors import DataError


class StoreError(DataError):
    """The history store cannot be used (newer schema, not a database, unreachable,
    unknown robot or calibration)."""
