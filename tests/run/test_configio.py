"""Config files: exact round trips and named differences."""

import dataclasses
import json
import typing

import pytest

from hrljax.envs import make_config
from hrljax.hrl.config import NetConfig, TrainConfig
from hrljax.run import configio, rundir, source
from hrljax.run.errors import UserError
from hrljax.run.source import SOURCE_FILE, Source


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
  path = tmp_path / "config.json"
  data = configio.to_dict(TrainConfig())
  data["num_legs"] = 3
  path.write_text(json.dumps(data))
  with pytest.raises(ValueError, match="num_legs"):
    configio.load(TrainConfig, str(path))


def _run_with(tmp_path, dotted: str, value) -> str:
  """A run directory whose config.json holds `value` at the dotted field."""
  data = configio.to_dict(TrainConfig())
  *parents, name = dotted.split(".")
  node = data
  for p in parents:
    node = node[p]
  node[name] = value
  run = tmp_path / "run"
  run.mkdir()
  (run / "config.json").write_text(json.dumps(data))
  return str(run)


BAD_FIELDS = [
    ("agent", "ppo", "unknown agent 'ppo'; valid agents: hrl, flat, flat-minimap, hrl-noguide"),
    ("guide_metric", "cosin", "guide_metric must be one of 'projection', 'cosine', 'euclidean', "
     "got 'cosin'"),
    ("guide_form", "sum", "guide_form must be one of 'average', 'progress', got 'sum'"),
    ("hl.entropy_cost_final", -0.5, "hl.entropy_cost_final must be >= 0, got -0.5"),
    ("ll.entropy_cost_final", "low", "ll.entropy_cost_final must be a number, got 'low'"),
    ("ll_discount_mode", "blok",
     "ll_discount_mode must be one of 'constant', 'block', got 'blok'"),
    ("ll_boundary_discount", 1.5, "ll_boundary_discount must be >= 0 and <= 1, got 1.5"),
    ("ll_boundary_discount", 0.5,
     "ll_boundary_discount=0.5 acts in ll_discount_mode 'block' only (got 'constant')"),
    ("ll_fall_reward", float("inf"), "ll_fall_reward must be finite, got inf"),
    ("hl_goal_reward", float("nan"), "hl_goal_reward must be finite, got nan"),
    ("ll_goal", "finish", "ll_goal must be one of 'terminal', 'bootstrap', got 'finish'"),
    ("env.arena.layout", "grid", "env.arena.layout must be one of 'random', 'fixed', got 'grid'"),
    ("body", "octopus", "unknown body 'octopus'"),
    ("num_envs", 0, "num_envs must be at least 1, got 0"),
    ("k", -5, "k must be at least 1, got -5"),
    ("ll.num_minibatches", 7, "ll.num_minibatches=7 does not divide the 2560 LL samples"),
    ("hl.learning_rate", -0.1, "hl.learning_rate must be > 0, got -0.1"),
    ("ll.discount", 1.5, "ll.discount must be > 0 and <= 1, got 1.5"),
    ("ll.gae_lambda", float("nan"), "ll.gae_lambda must be >= 0 and <= 1, got nan"),
    ("env.timestep", 0.0, "env.timestep must be > 0, got 0.0"),
    ("env.physics", "cpp", "env.physics must be one of 'jax', 'warp', got 'cpp'"),
    ("env.solver_iterations", 0, "env.solver_iterations must be >= 1, got 0"),
    ("env.minimap_back_fraction", 1.0,
     "env.minimap_back_fraction must be >= 0 and < 1, got 1.0"),
    ("env.init_pos_noise", -1.0, "env.init_pos_noise must be >= 0, got -1.0"),
    ("env.arena.width", 0.0, "env.arena.width must be > 0, got 0.0"),
    ("env.arena.n_walls", 0, "env.arena.n_walls must be at least 1, got 0"),
    ("net.ray_hidden", [64, 0], "net.ray_hidden must hold sizes of at least 1, got (64, 0)"),
    ("num_envs", "8", "num_envs must be an integer, got '8'"),
    ("num_envs", True, "num_envs must be an integer, got True"),
    ("freeze_hl", 1, "freeze_hl must be true or false, got 1"),
    ("hl.learning_rate", "fast", "hl.learning_rate must be a number, got 'fast'"),
    ("net.ray_hidden", 64, "net.ray_hidden must be a list, got 64"),
    ("env.arena.coverage_range", [0.6], "env.arena.coverage_range must hold 2 values, got [0.6]"),
    ("env", 3, "env must be an object of EnvConfig fields, got 3"),
    ("env.arena.walls", 3, "unknown ArenaConfig field(s) env.arena.walls"),
]


@pytest.mark.parametrize("dotted, value, message", BAD_FIELDS,
                         ids=[f"{d}={v!r}" for d, v, _ in BAD_FIELDS])
def test_a_bad_config_file_is_one_line_naming_the_field(tmp_path, dotted, value, message):
  """config.json is checked as the command line checks its flags (every choice, range and
  type), whether a run resumes from it or is read by transfer, render and load_policy."""
  run = _run_with(tmp_path, dotted, value)
  with pytest.raises(UserError) as e:
    rundir.load_config(run)
  text = str(e.value)
  assert text.startswith(f"cannot read {run}/config.json: ") and message in text, text
  assert "\n" not in text


@pytest.mark.parametrize("agent", ["flat", "flat-minimap", "hrl-noguide"])
def test_goal_bootstrap_is_refused_where_the_ll_learns_the_task(agent):
  """An LL trained on the task reward has reached its task's end at the goal: only a guided LL
  may bootstrap there."""
  TrainConfig(ll_goal="bootstrap").validate()
  with pytest.raises(ValueError, match=f"ll_goal 'bootstrap' is for an LL trained on the "
                     f"guiding reward; the '{agent}' agent's"):
    TrainConfig(agent=agent, ll_goal="bootstrap").validate()


@pytest.mark.parametrize("agent", ["flat", "flat-minimap", "hrl-scripted"])
def test_hl_goal_reward_is_refused_without_a_trained_hl(agent):
  TrainConfig(hl_goal_reward=10.0).validate()
  TrainConfig(agent="hrl-noguide", hl_goal_reward=10.0).validate()
  TrainConfig(agent=agent).validate()
  with pytest.raises(ValueError, match=f"hl_goal_reward=10 is paid to a trained HL; the "
                     f"'{agent}' agent has none"):
    TrainConfig(agent=agent, hl_goal_reward=10.0).validate()


def test_every_literal_field_is_checked():
  """The Literal fields of the configs are the ones BAD_FIELDS covers (a new one needs a row)."""
  def literals(cls, prefix=""):
    out = []
    for name, hint in typing.get_type_hints(cls).items():
      if dataclasses.is_dataclass(hint):
        out += literals(hint, f"{prefix}{name}.")
      elif typing.get_origin(hint) is typing.Literal:
        out.append(prefix + name)
    return out
  assert set(literals(TrainConfig)) <= {d for d, _, _ in BAD_FIELDS}


BAD_SOURCES = [
    ("hl", "thaw", "hl must be one of 'frozen', 'finetune', None, got 'thaw'"),
    ("ll", "frozen", "ll must be one of 'fresh', 'finetune', got 'frozen'"),
    ("ll", None, "ll must be a string, got None"),
    ("dst", "octopus", "dst must be one of the bodies"),
    ("source_update", -1, "source_update must be >= 0, got -1"),
    ("source_members", [0, 2], "source_members must index the 2 source_seeds, got [0, 2]"),
    ("source_seeds", "0 3", "source_seeds must be a list, got '0 3'"),
    ("src", None, "src must be a string, got None"),
]


@pytest.mark.parametrize("name, value, message", BAD_SOURCES,
                         ids=[f"{n}={v!r}" for n, v, _ in BAD_SOURCES])
def test_a_bad_source_file_is_one_line_naming_the_field(tmp_path, name, value, message):
  good = Source(source_run="runs/x", source_update=2, src="ball", dst="ant", hl="frozen",
                ll="fresh", source_seeds=(0, 3), source_members=(0, 1))
  configio.save(good, str(tmp_path / SOURCE_FILE))
  assert source.read(str(tmp_path)) == good
  data = json.loads((tmp_path / SOURCE_FILE).read_text())
  data[name] = value
  (tmp_path / SOURCE_FILE).write_text(json.dumps(data))
  with pytest.raises(ValueError) as e:
    source.read(str(tmp_path))
  assert str(e.value).startswith(f"cannot read {tmp_path}/{SOURCE_FILE}: ")
  assert message in str(e.value) and "\n" not in str(e.value)


def test_a_source_file_missing_a_field_names_it(tmp_path):
  (tmp_path / SOURCE_FILE).write_text(json.dumps({"source_run": "runs/x", "src": "ball",
                                                  "dst": "ant", "hl": None, "ll": "fresh"}))
  with pytest.raises(ValueError, match="missing Source field.s. source_update$"):
    source.read(str(tmp_path))
