import os
import sys
import tempfile

import pytest

sys.path.insert(0, os.path.dirname(__file__))
# the tests never read or fill the user's own FE cache
os.environ["METAGEN_CACHE"] = tempfile.mkdtemp(prefix="metagen-test-cache-")

from metagen.api import build  # noqa: E402
from metagen.design import Design  # noqa: E402

try:
    from hypothesis import settings

    # CI draws the same examples every run (no flaky reds); "long" explores afresh
    settings.register_profile("ci", max_examples=12, deadline=None, derandomize=True)
    settings.register_profile("long", max_examples=500, deadline=None)
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
except ImportError:  # hypothesis is a test extra
    pass


@pytest.fixture(scope="session")
def paper():
    return Design()


@pytest.fixture(scope="session")
def paper_build(paper):
    return build(paper)
