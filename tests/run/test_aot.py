"""`hrljax.run.aot`: lowered modules kept on disk, read back without tracing."""

import os

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.run import aot, checkpoint, loop, rundir

from tests.run.conftest import tiny_config


@flax.struct.dataclass
class Pair:
  x: jax.Array
  y: jax.Array
  scale: float = flax.struct.field(pytree_node=False, default=2.0)


def step(p: Pair, k: jax.Array) -> tuple[Pair, dict[str, jax.Array]]:
  """A small function of a dataclass with a static field: a scan, a matmul, a random draw."""
  noise = jax.random.normal(k, p.x.shape)
  x, ys = jax.lax.scan(lambda c, _: (jnp.tanh(c @ p.y) * p.scale, c.sum()), p.x + noise, None,
                       length=3)
  return Pair(x=x, y=p.y + 1, scale=p.scale), {"sums": ys, "mean": x.mean()}


def args(n: int = 4, dtype=jnp.float32) -> tuple[Pair, jax.Array]:
  x = jnp.arange(n * n, dtype=dtype).reshape(n, n) / (n * n)
  return Pair(x=x, y=jnp.eye(n, dtype=dtype) * 0.5), jax.random.PRNGKey(3)


def files(store: str) -> list[str]:
  return sorted(os.listdir(store)) if os.path.isdir(store) else []


def assert_bitwise(a, b) -> None:
  """Equal trees, every leaf equal (NaN where the other has NaN: an episode not yet ended)."""
  assert jax.tree.structure(a) == jax.tree.structure(b)
  for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    assert np.array_equal(np.asarray(u), np.asarray(v), equal_nan=True)


def never_traced(*_):
  raise AssertionError("traced although its module is in the store")


def test_a_new_function_reads_the_module_back_without_tracing(tmp_path):
  """The first `Function` traces `step` and keeps its module; a second one, as in a new
  process, with a function that fails when called, reads the module back and computes what
  `jax.jit(step)` computes, bitwise, static field and tree included."""
  store = str(tmp_path / "aot")
  first = aot.Function(step, "step", "cfg", store)
  out = first(*args())
  assert [how for _, how, _ in first.events] == ["traced"]
  assert len(files(store)) == 1 and files(store)[0].startswith("step-")
  second = aot.Function(never_traced, "step", "cfg", store)
  again = second(*args())
  assert [how for _, how, _ in second.events] == ["loaded"]
  assert again[0].scale == 2.0
  assert_bitwise(again, jax.jit(step)(*args()))
  assert_bitwise(out, again)


def test_each_signature_config_and_environment_has_its_own_module(tmp_path, monkeypatch):
  """Another shape, dtype, weak type, static field or config is another file, and so is a
  change of the code or library versions (`_environment`): nothing stale is read."""
  store = str(tmp_path / "aot")
  f = aot.Function(step, "step", "cfg", store)
  f(*args())
  f(*args())
  assert len(files(store)) == 1 and len(f.events) == 1  # the same signature: one executable
  f(*args(n=3))
  f(*args(dtype=jnp.float16))
  p, k = args()
  f(p.replace(scale=3.0), k)
  f(Pair(x=p.x, y=p.y + 0.0 * jnp.float32(1)), k)  # the same avals: no new module
  assert len(files(store)) == 4
  aot.Function(step, "step", "other cfg", store)(*args())
  assert len(files(store)) == 5
  monkeypatch.setattr(aot, "_environment", lambda: "other code")
  g = aot.Function(step, "step", "cfg", store)
  g(*args())
  assert [how for _, how, _ in g.events] == ["traced"] and len(files(store)) == 6
  weak, strong = aot.signature(*jax.tree.flatten((1.0, jnp.float32(1.0))))[1]
  assert weak[2] and not strong[2]


def test_an_unreadable_module_is_traced_again_and_replaced(tmp_path):
  """A truncated file (a kill mid-write of another writer, a full disk) is traced again and
  written anew, and read back after that."""
  store = str(tmp_path / "aot")
  aot.Function(step, "step", "cfg", store)(*args())
  (name,) = files(store)
  path = os.path.join(store, name)
  with open(path, "r+b") as f:
    f.truncate(100)
  f = aot.Function(step, "step", "cfg", store)
  assert_bitwise(f(*args()), jax.jit(step)(*args()))
  assert [how for _, how, _ in f.events] == ["traced"] and os.path.getsize(path) > 100
  h = aot.Function(never_traced, "step", "cfg", store)
  h(*args())
  assert [how for _, how, _ in h.events] == ["loaded"]


@pytest.mark.filterwarnings("ignore:Some donated buffers were not usable")
def test_donation_and_no_store(tmp_path):
  """`donate=True` gives the arguments' buffers to the executable, as `donate_argnums`; without
  a store nothing is written and every new `Function` traces."""
  p, k = args()
  f = aot.Function(step, "step", "cfg", None, donate=True)
  out = f(p, k)
  assert p.x.is_deleted() and not out[0].x.is_deleted()
  assert_bitwise(out, jax.jit(step)(*args()))
  assert not os.listdir(tmp_path)


def test_what_export_cannot_take_is_jitted_in_place(tmp_path):
  """A host callback (which `jax.export` refuses to serialize) still runs, traced by `jax.jit`
  in every process, nothing kept."""
  def with_callback(p, k):
    q, m = step(p, k)
    doubled = jax.pure_callback(lambda a: np.asarray(a) * 2, jax.ShapeDtypeStruct((), q.x.dtype),
                                m["mean"])
    return q, {**m, "doubled": doubled}

  store = str(tmp_path / "aot")
  f = aot.Function(with_callback, "cb", "cfg", store)
  out = f(*args())
  assert float(out[1]["doubled"]) == pytest.approx(2 * float(out[1]["mean"]))
  assert [how for _, how, _ in f.events] == ["traced"] and not files(store)


def test_prepare_compiles_every_function_before_its_first_call(tmp_path):
  """`prepare` makes each `Function`'s executable ready (the calls after it trace nothing)
  and leaves other callables alone."""
  store = str(tmp_path / "aot")
  f = aot.Function(step, "f", "cfg", store)
  g = aot.Function(lambda p, k: step(p, k)[1], "g", "cfg", store)
  plain = jax.jit(step)
  events = aot.prepare([(f, args()), (g, args()), (plain, args())])
  assert sorted((name, how) for name, how, _ in events) == [("f", "traced"), ("g", "traced")]
  assert aot.prepare([(f, args())]) == []
  f.fn = g.fn = never_traced  # ready: a call neither traces nor reads the store
  assert_bitwise(f(*args()), plain(*args()))
  assert_bitwise(g(*args()), plain(*args())[1])


def test_the_training_step_from_its_module_computes_what_jax_jit_computes():
  """Three updates of the tiny config through `Function` (the module `jax.export` lowered,
  compiled under `jax.jit`) and through `jax.jit` of the same function: bitwise equal."""
  fns = loop.compiled(tiny_config())
  state = fns.init(loop.member_keys((0,)), None, None)
  ours = aot.Function(fns.population.update, "update", "tiny", None)
  a = b = state
  for _ in range(3):
    a, b = jax.jit(fns.population.update)(a), ours(b)
    a, b = a[0], b[0]
  assert_bitwise(a, b)


def test_a_second_training_run_reads_every_module_and_trains_the_same(tmp_path, monkeypatch):
  """`loop.train` twice on one config with a fresh store, the second as a new process would
  (no functions kept in memory): it reads the training functions back instead of tracing them,
  says so in its log and summary, and ends with the first run's metrics and parameters,
  bitwise."""
  store = str(tmp_path / "aot")
  monkeypatch.setattr(loop.cache, "modules_dir", lambda: store)
  cfg = tiny_config(total_steps=160, seed=11)
  runs = []
  for name in ("first", "second"):
    loop._compiled.cache_clear()  # pylint: disable=protected-access
    lines = []
    summary = loop.train(cfg, str(tmp_path / name), log=lines.append)
    runs.append((lines, summary))
  loop._compiled.cache_clear()  # pylint: disable=protected-access
  (first_lines, first), (second_lines, second) = runs
  assert set(first["compile"]["functions"].values()) == {"traced"}
  assert second["compile"]["functions"] == {"update": "loaded", "restart": "loaded",
                                            "evaluate": "loaded"}
  assert any(line.startswith("compiled in ") and "update loaded" in line
             for line in second_lines)
  assert {f.split("-")[0] for f in files(store)} == {"init", "restart", "update", "evaluate"}
  timings = ("seconds", "steps_per_sec", "population_steps_per_sec")
  records = [[{k: v for k, v in r.items() if k not in timings}
              for r in loop.metrics.read(str(tmp_path / name))] for name in ("first", "second")]
  assert records[0] == records[1] and len(records[0]) == 5
  ckpts = [checkpoint.leaves(os.path.join(str(tmp_path / name), rundir.CHECKPOINT_DIR))
           for name in ("first", "second")]
  assert ckpts[0].keys() == ckpts[1].keys() and len(ckpts[0]) > 10
  for key, leaf in ckpts[0].items():
    np.testing.assert_array_equal(leaf, ckpts[1][key], err_msg=key)
