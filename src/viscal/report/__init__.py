"""Reports: the paper's tables, result summaries (text and JSON)."""
