import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import energyfn  # noqa: E402


@pytest.fixture(scope="session")
def case1():
    return energyfn.load_case("ieee14_mixed").variant("case1")


@pytest.fixture(scope="session")
def model1(case1):
    return energyfn.build_model(case1)


@pytest.fixture(scope="session")
def sep1(model1):
    return energyfn.find_sep(model1)
