"""The ``risefly reproduce`` report: figures, HTML/CSV/JSON writer and the atomic orchestrator."""

from risefly.report.reproduce import ReproduceOutcome, reproduce

__all__ = ["ReproduceOutcome", "reproduce"]
