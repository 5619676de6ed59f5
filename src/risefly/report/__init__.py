"""The ``risefly reproduce`` report: figures, HTML/CSV/JSON writer and the atomic orchestrator."""

from risefly.report.reproduction import ReproduceOutcome, reproduce

__all__ = ["ReproduceOutcome", "reproduce"]
