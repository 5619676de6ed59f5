import tomllib
from pathlib import Path

import numpy as np
import pytest

from risefly.scenario import load_scenario

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session", autouse=True)
def _engines_compiled(request):
    """Compile every engine first, on all cores (``risefly precompile``), when most of the suite runs.

    On a fresh install the suite's time is mostly numba compiling each controller into each engine,
    one test after another on one core; done first, in parallel, the tests then load it from the
    cache. A no-op once done for these sources. A small selection compiles only what it needs.
    """
    if len(request.session.items) < 50:
        return
    from risefly.precompile import precompile

    precompile()


@pytest.fixture(scope="session")
def thesis_tables():
    """The thesis' published numbers as risefly ships them (studies/published.toml): no outside file."""
    from risefly.studies.catalog import load_catalog

    return load_catalog().published


@pytest.fixture(scope="session")
def shared_transcription():
    """The project's independent transcription beside the repository (only to check the shipped copy)."""
    path = SHARED / "thesis_tables.toml"
    if not path.exists():
        pytest.skip("shared/thesis_tables.toml not found beside the repository")
    with path.open("rb") as fh:
        return tomllib.load(fh)


@pytest.fixture()
def osprey_scenario():
    return load_scenario("osprey")


def random_lower(rng, m):
    return np.tril(rng.normal(size=(m, m)), -1) + np.eye(m)
