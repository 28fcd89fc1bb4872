"""Can the HL's network see the gaps? Supervised imitation of the scripted HL from the HL's input.

    python -m experiments.hl_probe [--arena short] [--samples 20000] [--steps 3000]
        [--batch 256] [--seed 0] [--out DIR]

The learned HL and the scripted one (`hrljax.hrl.scripted`) read the same input: the minimap
and the pose. This probe trains the HL's own policy network (`HighLevel`, the default
`NetConfig`, the HL's Adam step size) by cross-entropy to output the rule's subgoal, on walkers
placed uniformly over the free corridor of training-pool layouts (heading uniform), and measures
how often its greedy choice agrees with the rule on layouts of the fresh pool, which it never
saw. High agreement says the network resolves where the gaps are from its input, so an HL
that does not steer is a matter of what RL teaches it, not of what it can see. Baselines:
always east, and the most common subgoal.

Writes `OUT/hl_probe.json` (settings, class shares, agreement over steps) and `OUT/hl_probe.png`
(agreement on train and fresh layouts against steps); default OUT: runs/hl-probe-<arena>.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training.acme import running_statistics
from flax import struct
from matplotlib.figure import Figure

from hrljax.envs import ARENAS, make_config
from hrljax.envs import minimap as mm
from hrljax.envs.arena import make_layouts, wall_rects
from hrljax.envs.config import EnvConfig
from hrljax.hrl import networks, scripted
from hrljax.hrl.agent import HighLevel
from hrljax.hrl.config import N_SUBGOALS, NetConfig, PPOConfig
from hrljax.run.errors import ArgumentParser, UserError, check_writable_dir, cli

CLEARANCE_M = 0.3
"""How far a placed walker's centre stays from every wall (the ball's radius)."""


@struct.dataclass
class Samples:
  """Walkers placed in layouts: the HL's inputs and the rule's subgoals, (N, ...).

  Attributes:
    x: the HL's input (minimap (N, H, W), pose vector (N, 4)).
    label: (N,) int32 the scripted HL's subgoal.
    layout: (N,) int32 the layout's index in its pool.
  """

  x: networks.HLInput
  label: jax.Array
  layout: jax.Array


def place(cfg: EnvConfig, split: str, n: int, key: jax.Array) -> Samples:
  """`n` walkers in layouts of pool `split`, uniform over the free corridor from the start to
  the goal line (at least `CLEARANCE_M` from every wall), headings uniform.

  Raises:
    ValueError: when fewer than `n` of 4n candidate placements are free (walls too dense).
  """
  a = cfg.arena
  pool = make_layouts(a, split)
  size = pool.wall_x.shape[0]
  k_layout, k_x, k_y, k_yaw = jax.random.split(key, 4)
  m = 4 * n
  idx = jax.random.randint(k_layout, (m,), 0, size)
  half = a.width / 2.0 - CLEARANCE_M
  pos = jnp.stack([jax.random.uniform(k_x, (m,), minval=0.0, maxval=a.goal_x),
                   jax.random.uniform(k_y, (m,), minval=-half, maxval=half)], axis=-1)
  rects = jax.vmap(lambda l: wall_rects(l, a))(pool)[idx]                    # (m, n_walls, 4)
  dx = jnp.maximum(jnp.maximum(rects[..., 0] - pos[:, :1], pos[:, :1] - rects[..., 1]), 0.0)
  dy = jnp.maximum(jnp.maximum(rects[..., 2] - pos[:, 1:], pos[:, 1:] - rects[..., 3]), 0.0)
  free = np.asarray(jnp.all(jnp.hypot(dx, dy) >= CLEARANCE_M, axis=-1))
  keep = np.flatnonzero(free)[:n]
  if keep.size < n:
    raise ValueError(f"only {keep.size} of {m} placements are free of walls; need {n}")
  idx, pos = idx[keep], pos[keep]
  yaw = jax.random.uniform(k_yaw, (n,), minval=-jnp.pi, maxval=jnp.pi)
  cmaps = jax.vmap(lambda l: mm.course_map(l, cfg))(pool)
  window = jax.vmap(lambda c, p: mm.minimap(c, p, cfg))(cmaps[idx], pos)
  label = jax.vmap(lambda w, p: scripted.subgoal(w, p, cfg))(window, pos)
  vec = jnp.concatenate([pos, jnp.stack([jnp.cos(yaw), jnp.sin(yaw)], -1)], axis=-1)
  return Samples(x=networks.HLInput(minimap=window, vec=vec), label=label, layout=idx)


@dataclasses.dataclass(frozen=True)
class Probe:
  """The HL's policy network trained to imitate the rule.

  Attributes:
    hl: the HL (its network sizes).
    optimizer: Adam at the HL's PPO step size.
  """

  hl: HighLevel
  optimizer: optax.GradientTransformation

  def init(self, key: jax.Array, train: Samples):
    """Fresh parameters, the normaliser fitted to the training inputs, the optimiser state."""
    params = self.hl.init(key, jax.tree.map(lambda v: v[0], train.x))
    params = params.replace(normalizer=running_statistics.update(params.normalizer, train.x))
    return params, self.optimizer.init(params.nets.policy)

  def loss(self, policy, params, batch: Samples) -> jax.Array:
    p = params.replace(nets=params.nets.replace(policy=policy))
    logits = self.hl.logits(p, batch.x)
    return jnp.mean(optax.softmax_cross_entropy_with_integer_labels(logits, batch.label))

  def step(self, params, opt_state, batch: Samples):
    """One Adam step on the cross-entropy of a batch."""
    loss, grad = jax.value_and_grad(self.loss)(params.nets.policy, params, batch)
    updates, opt_state = self.optimizer.update(grad, opt_state, params.nets.policy)
    policy = optax.apply_updates(params.nets.policy, updates)
    return params.replace(nets=params.nets.replace(policy=policy)), opt_state, loss

  def agreement(self, params, samples: Samples) -> jax.Array:
    """() share of samples whose greedy subgoal is the rule's."""
    return jnp.mean(jnp.argmax(self.hl.logits(params, samples.x), -1) == samples.label)


def train_probe(cfg: EnvConfig, samples: int, steps: int, batch: int, seed: int,
                every: int = 250, log=print) -> dict:
  """Places `samples` walkers on training layouts and as many on fresh ones, trains the probe
  for `steps` batches and returns the record written to hl_probe.json."""
  key = jax.random.PRNGKey(seed)
  k_train, k_fresh, k_init, k_batches = jax.random.split(key, 4)
  train, fresh = place(cfg, "train", samples, k_train), place(cfg, "fresh", samples, k_fresh)
  probe = Probe(HighLevel(NetConfig()), optax.adam(PPOConfig().learning_rate))
  params, opt_state = probe.init(k_init, train)
  step = jax.jit(probe.step)
  agree = jax.jit(probe.agreement)
  shares = np.bincount(np.asarray(fresh.label), minlength=N_SUBGOALS) / samples
  curve, t0 = [], time.time()
  for s in range(steps + 1):
    if s % every == 0 or s == steps:
      row = {"step": s, "train": float(agree(params, train)), "fresh": float(agree(params, fresh))}
      curve.append(row)
      log(f"step {s}  agreement: train layouts {100 * row['train']:.1f}%  fresh layouts "
          f"{100 * row['fresh']:.1f}%  ({time.time() - t0:.0f} s)")
    if s < steps:
      pick = jax.random.randint(jax.random.fold_in(k_batches, s), (batch,), 0, samples)
      params, opt_state, _ = step(params, opt_state, jax.tree.map(lambda v: v[pick], train))
  return {"samples": samples, "steps": steps, "batch": batch, "seed": seed,
          "learning_rate": PPOConfig().learning_rate, "net": dataclasses.asdict(NetConfig()),
          "fresh_label_shares": shares.tolist(), "always_east": float(shares[0]),
          "most_common": float(shares.max()), "curve": curve}


def plot(record: dict, path: str, title: str) -> None:
  """Agreement with the rule on train and fresh layouts against steps, with the baselines."""
  fig = Figure(figsize=(6, 3.5))
  ax = fig.subplots()
  steps = [r["step"] for r in record["curve"]]
  for name in ("train", "fresh"):
    ax.plot(steps, [100 * r[name] for r in record["curve"]], label=f"{name} layouts")
  ax.axhline(100 * record["always_east"], color="grey", ls="--", label="always east")
  ax.set(xlabel="Adam steps", ylabel="agreement with the rule (%)", ylim=(0, 100), title=title)
  ax.legend(loc="lower right")
  fig.tight_layout()
  fig.savefig(path, dpi=120)


def main(argv: list[str]) -> int:
  p = ArgumentParser(prog="experiments.hl_probe", description=__doc__.split("\n")[0])
  p.add_argument("--arena", choices=sorted(ARENAS), default="short")
  p.add_argument("--samples", type=int, default=20_000)
  p.add_argument("--steps", type=int, default=3000)
  p.add_argument("--batch", type=int, default=256)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", default=None)
  args = p.parse_args(argv)
  for name in ("samples", "steps", "batch"):
    if getattr(args, name) < 1:
      raise UserError(f"--{name} must be at least 1, got {getattr(args, name)}")
  out = args.out or os.path.join("runs", f"hl-probe-{args.arena}")
  check_writable_dir(out, "--out")
  record = train_probe(make_config(args.arena), args.samples, args.steps, args.batch, args.seed)
  record["arena"] = args.arena
  os.makedirs(out, exist_ok=True)
  with open(os.path.join(out, "hl_probe.json"), "w") as f:
    json.dump(record, f, indent=1)
  plot(record, os.path.join(out, "hl_probe.png"),
       f"HL network imitating the scripted HL ({args.arena} arena)")
  print(f"wrote {out}/hl_probe.json and hl_probe.png", file=sys.stderr)
  return 0


if __name__ == "__main__":
  sys.exit(cli(main))
