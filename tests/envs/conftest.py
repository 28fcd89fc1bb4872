"""Session fixtures of tests/envs: one cache of compiled envs and rollouts for every test."""

from __future__ import annotations

import pathlib
from typing import Iterator

import pytest

from .rollouts import Bodies


def pytest_configure(config):
  config.addinivalue_line(
      "markers", "bodies(*names): env bodies a test uses besides its `body` parameter")


def bodies_used(items) -> list[str]:
  """The bodies the collected tests of this folder use, in test order: `body` parameters and
  `bodies` marks."""
  here, used = pathlib.Path(__file__).parent, []
  for item in items:
    if here not in pathlib.Path(item.path).parents:
      continue
    callspec = getattr(item, "callspec", None)
    names = [callspec.params["body"]] if callspec and "body" in callspec.params else []
    for mark in item.iter_markers("bodies"):
      names.extend(mark.args)
    for name in names:
      if name not in used:
        used.append(name)
  return used


@pytest.fixture(scope="session")
def bodies(request) -> Iterator[Bodies]:
  """The session's compiled envs and rollouts; every body the selected tests use starts
  building in the background when the first test asks for this fixture."""
  cache = Bodies()
  cache.prefetch(bodies_used(request.session.items))
  yield cache
  cache.close()
