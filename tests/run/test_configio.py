"""Config files: exact round trips and named differences."""

import dataclasses

from hrljax.envs import make_config
from hrljax.hrl.config import NetConfig, TrainConfig
from hrljax.run import configio


def test_round_trip_keeps_every_nested_field(tmp_path):
  cfg = TrainConfig(body="ant-2legs", agent="flat-minimap", env=make_config("short", ray_max=7.5),
                    net=NetConfig(ray_hidden=(32, 16)), seed=7)
  path = str(tmp_path / "config.json")
  configio.save(cfg, path)
  back = configio.load(TrainConfig, path)
  assert back == cfg
  assert back.net.ray_hidden == (32, 16) and isinstance(back.net.ray_hidden, tuple)
  assert back.env.arena.n_walls == 3


def test_differences_are_dotted_names():
  a = TrainConfig(env=make_config("full"))
  b = dataclasses.replace(a, seed=3, env=make_config("short", time_limit=10))
  diff = configio.differences(a, b)
  assert "seed" in diff and "env.time_limit" in diff and "env.arena.n_walls" in diff
  assert "body" not in diff
  assert configio.differences(a, b, ignore=("seed", "env")) == []


def test_unknown_field_is_named(tmp_path):
  import json
  import pytest
  path = tmp_path / "config.json"
  data = configio.to_dict(TrainConfig())
  data["num_legs"] = 3
  path.write_text(json.dumps(data))
  with pytest.raises(ValueError, match="num_legs"):
    configio.load(TrainConfig, str(path))
