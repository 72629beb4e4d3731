"""The mutation check (tests/mutations.py): every listed one-line bug makes its covering tests fail.

The full run copies the repository once per mutation and compiles MJX each time (~15 min on
2 CPU cores), so it runs only with MJX_QUAD_MUTATIONS=1:

    MJX_QUAD_MUTATIONS=1 python -m pytest -q tests/test_mutations.py -s

The list itself is checked on every run (file reads only): a mutation whose old text no longer
occurs exactly once in the code is an error, so the list cannot go stale silently.
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import mutations  # noqa: E402


def test_every_mutation_still_applies():
  assert mutations.check_all() == []
  assert len(mutations.MUTATIONS) >= 20


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("MJX_QUAD_MUTATIONS") != "1",
                    reason="set MJX_QUAD_MUTATIONS=1 to run the mutation check (~15 min on 2 cores)")
def test_every_mutation_is_caught():
  r = subprocess.run([sys.executable, mutations.__file__], cwd=mutations.REPO)
  assert r.returncode == 0, "a mutation survived (see the output above)"
