"""The calibration history: every calibration of every robot in one database (SQLite by
default, PostgreSQL for a fleet), their comparison with a significance test, and the drift
alarm (docs/history.md)."""
