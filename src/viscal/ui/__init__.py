"""The displays of viscal: the live (GenVisCalData), summary (SumVisCal) and review
(RoboVisCal) pages of one local web application (``viscal serve``); see ``docs/ui.md``."""
