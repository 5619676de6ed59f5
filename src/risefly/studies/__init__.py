"""The thesis' studies as data (:mod:`~risefly.studies.catalog`), their runners and results."""

from risefly.studies.catalog import Catalog, Study, load_catalog
from risefly.studies.results import Cell, ResultTable, StudyResult
from risefly.studies.robustness import perturbed_plants, robustness_runs

__all__ = [
    "Catalog",
    "Cell",
    "ResultTable",
    "Study",
    "StudyResult",
    "load_catalog",
    "perturbed_plants",
    "robustness_runs",
]
