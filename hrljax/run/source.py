"""`source.json` of a transfer run: where its initial parameters came from, written once when
the run starts and validated whenever it is read back."""

from __future__ import annotations

import dataclasses
import os
from typing import Literal

from hrljax.envs.config import check_choices
from hrljax.run import configio

SOURCE_FILE = "source.json"

HLMode = Literal["frozen", "finetune"]
"""How a transfer trains the source's HL: kept as it is, or trained further."""

LLMode = Literal["fresh", "finetune"]
"""How a transfer's LL starts: new parameters, or the source's (equal sizes only)."""


@dataclasses.dataclass(frozen=True)
class Source:
  """A transfer's source.

  Attributes:
    source_run: the source run's directory.
    source_update: the update of the source checkpoint the parameters came from.
    src: the source's body.
    dst: the transfer's body.
    hl: how the HL is trained: 'frozen' or 'finetune' (None: a flat agent, no HL).
    ll: how the LL starts: 'fresh' or 'finetune' (the source's).
    source_seeds: the source's member seeds (empty in files written before populations).
    source_members: for each member of the transfer, the source member it started from.
  """

  source_run: str
  source_update: int
  src: str
  dst: str
  hl: HLMode | None
  ll: LLMode
  source_seeds: tuple[int, ...] = ()
  source_members: tuple[int, ...] = ()

  def validate(self) -> None:
    """Raises ValueError with a one-line message naming the field that is out of range."""
    from hrljax.envs import BODIES
    check_choices(self)
    for name in ("src", "dst"):
      if getattr(self, name) not in BODIES:
        raise ValueError(f"{name} must be one of the bodies {', '.join(BODIES)}, got "
                         f"{getattr(self, name)!r}")
    if self.source_update < 0:
      raise ValueError(f"source_update must be >= 0, got {self.source_update}")
    size = len(self.source_seeds)
    if any(not 0 <= m < (size or float("inf")) for m in self.source_members):
      raise ValueError(f"source_members must index the {size} source_seeds, got "
                       f"{list(self.source_members)}")


def write(run_dir: str, source: Source) -> None:
  """Writes `source` to the run's `source.json` (atomically)."""
  configio.save(source, os.path.join(run_dir, SOURCE_FILE))


def read(run_dir: str) -> Source | None:
  """The run's validated `source.json`, or None when it has none (a run from scratch).

  Raises:
    ValueError: naming the file and the field, when it is not a valid source.
  """
  path = os.path.join(run_dir, SOURCE_FILE)
  if not os.path.exists(path):
    return None
  return configio.load_valid(Source, path)

