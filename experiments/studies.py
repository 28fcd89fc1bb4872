"""The paper's studies as data (`STUDIES`), run by `python -m experiments.study NAME`.

Budgets are env steps per member, by arena. Full arena: what the GPU runs needed: a ball or
damaged ball 12M (its soft settings' sources reach 50% held-out success at 9.8-12.3M), 24M for a
ball source that others transfer from (`SOFT_SOURCE`), the ant from scratch ~100M (120M for an
ant that others transfer from or that is compared on its own), and 60M for each damaged-ant and
ball -> ant destination. Short arena (what fits a CPU): ball and damaged ball 1M, every ant 3M.

Every arm trains with `hrljax.train`'s defaults for its body but for its flags: a hierarchical
agent on a ball takes the soft settings (`hrljax.train.SOFT_HRL`); the arms recorded before
they became the ball's defaults pin the settings they ran with (`CONSTANT`).
"""

from __future__ import annotations

from experiments.study import Arm, Comparison, Study

BALL = {"short": 1_000_000, "full": 12_000_000}
DAMAGED_BALL = {"short": 1_000_000, "full": 12_000_000}
ANT = {"short": 3_000_000, "full": 120_000_000}
ANT_DESTINATION = {"short": 3_000_000, "full": 60_000_000}

EVAL_10 = {"full": ("--eval-every", "10")}
"""Evaluations every 10 updates on the full arena (0.82M env steps at the GPU's 2048 envs)."""
EVAL_25 = {"full": ("--eval-every", "25")}
"""Every 25 updates (2.05M env steps) for the ant's long runs, where evaluation costs more: on
one H100 a 3-member ant population's evaluation (256 envs a member, 1000 steps, one after the
other) took 3.6-3.9 s against 0.3 s for an update, so evaluating every 10 updates spent 44-46%
of a call's wall (198 of 445 s; training 158 s, compile 89 s:
results/transfer-ant-ll-episode-gpu-h100-2026-12-23). Every 25, a 60M-step arm fits one call."""

CONSTANT = ("--k", "10", "--blocks-per-rollout", "4", "--guide-form", "average",
            "--ll-discount-mode", "constant", "--hl.entropy-cost", "0.01")
"""A hierarchical agent's settings on a ball before `hrljax.train.SOFT_HRL` became its
defaults (2026-12-24): the dataclass defaults, which the ant keeps (0.5 s subgoals, the LL's
discount over the whole episode, Eq. (1)'s guiding reward, a constant HL entropy bonus of 0.01).
Pinned in the ball arms of `hl-navigation` and `transfer-ant-ll`, recorded with them."""
SOFT_SOURCE = {"short": 1_000_000, "full": 24_000_000}
"""A ball source with the soft settings (`hrljax.train.SOFT_HRL`, the ball's defaults): on the
GPU's full arena 50% held-out success at 9.8-12.3M and 90% at 11.5-16.4M on 4 of seeds 0-4
(results/ball-to-ant-5-seeds-gpu-2026-12-24), so 24M where other arms transfer from it."""

HL_LL_MODES = (("frozen", "fresh"), ("frozen", "finetune"), ("finetune", "fresh"),
               ("finetune", "finetune"))


def _train(name: str, body: str, steps: dict[str, int], *flags: str) -> Arm:
  return Arm(name, "train", ("--body", body, *flags), steps=steps)


def _transfer(name: str, source: str, src: str, dst: str, steps: dict[str, int],
              *flags: str) -> Arm:
  return Arm(name, "transfer", ("--src", src, "--dst", dst, *flags), source=source, steps=steps)


def _hrl_transfer(source: str, src: str, dst: str, hl: str, ll: str, steps: dict[str, int],
                  prefix: str = "") -> Arm:
  return _transfer(f"{prefix}{hl}-{ll}", source, src, dst, steps, "--hl", hl, "--ll", ll)


def fig4_damaged_ball() -> Study:
  """Ball -> damaged ball: the four HL/LL modes against scratch, and the flat baseline."""
  transfers = tuple(_hrl_transfer("source", "ball", "damaged-ball", hl, ll, DAMAGED_BALL)
                    for hl, ll in HL_LL_MODES)
  arms = (_train("source", "ball", SOFT_SOURCE),
          _train("scratch", "damaged-ball", DAMAGED_BALL), *transfers,
          _train("flat-source", "ball", BALL, "--agent", "flat"),
          _transfer("flat-finetune", "flat-source", "ball", "damaged-ball", DAMAGED_BALL,
                    "--agent", "flat"),
          _train("flat-scratch", "damaged-ball", DAMAGED_BALL, "--agent", "flat"))
  comparisons = (*(Comparison(t.name, "scratch") for t in transfers),
                 Comparison("flat-finetune", "flat-scratch"),
                 *(Comparison(t.name, "flat-scratch") for t in transfers))
  return Study("fig4-damaged-ball",
               "Figure 4 (left): the ball's HL moved to the damaged ball (every gear inverted) "
               "with a frozen or finetuned HL and a fresh or finetuned LL, against the damaged "
               "ball from scratch; a flat agent finetuned from the ball against a flat agent "
               "from scratch.", arms, comparisons, EVAL_10)


def _damaged_ants(source: str) -> tuple[list[Arm], list[Comparison]]:
  """For each ant with legs welded (3, 2, 1 left): that body from scratch, and the HL of the ant
  arm `source` moved to it, frozen and finetuned, over a fresh LL; each against the scratch."""
  arms, comparisons = [], []
  for legs in ("3legs", "2legs", "1leg"):
    body = f"ant-{legs}"
    scratch = _train(f"{body}-scratch", body, ANT_DESTINATION)
    moved = [_hrl_transfer(source, "ant", body, hl, "fresh", ANT_DESTINATION, f"{body}-")
             for hl in ("frozen", "finetune")]
    arms += [scratch, *moved]
    comparisons += [Comparison(m.name, scratch.name) for m in moved]
  return arms, comparisons


def fig4_damaged_ant() -> Study:
  """Ant -> ant with 3, 2 or 1 working legs: frozen and finetuned HL against scratch."""
  arms, comparisons = _damaged_ants("source")
  return Study("fig4-damaged-ant",
               "Figure 4 (middle): the ant's HL moved to ants with legs welded (3, 2, 1 left), "
               "frozen or finetuned, each with a fresh LL, against each body from scratch.",
               (_train("source", "ant", ANT), *arms), tuple(comparisons), EVAL_25)


def fig4_ball_to_ant() -> Study:
  """Ball -> ant: frozen and finetuned HL with a fresh LL against the ant from scratch."""
  moved = tuple(_hrl_transfer("source", "ball", "ant", hl, "fresh", ANT_DESTINATION)
                for hl in ("frozen", "finetune"))
  return Study("fig4-ball-to-ant",
               "Figure 4 (right): the ball's HL moved to the ant (another body: the LL is "
               "always fresh), frozen or finetuned, against the ant from scratch.",
               (_train("source", "ball", SOFT_SOURCE), _train("scratch", "ant", ANT_DESTINATION),
                *moved), tuple(Comparison(m.name, "scratch") for m in moved), EVAL_25)


BASELINES = ("flat", "flat-minimap", "hrl-noguide")


def fig3() -> Study:
  """The HRL agent against the flat, flat-minimap and hrl-noguide baselines, ball and ant (the
  ant's arms evaluated every 25 updates on either arena, `EVAL_25`'s reason)."""
  arms, comparisons = [], []
  for body, steps, flags in (("ball", BALL, ()), ("ant", ANT, ("--eval-every", "25"))):
    arms += [_train(f"{agent}-{body}", body, steps, "--agent", agent, *flags)
             for agent in ("hrl", *BASELINES)]
    comparisons += [Comparison(f"hrl-{body}", f"{agent}-{body}") for agent in BASELINES]
  return Study("fig3",
               "Figure 3: the hierarchical agent against a flat agent, a flat agent that also "
               "sees the minimap, and the hierarchy with its LL on the task reward, on the "
               "ball and on the ant.", tuple(arms), tuple(comparisons), EVAL_10)


K_BLOCKS = ((1, 40), (5, 8), (10, 4), (20, 2), (50, 1))
"""(k, blocks per rollout): every rollout 40-50 LL steps, so an update's env steps stay put."""


def fig5_k() -> Study:
  """The ant with k in 1, 5, 10, 20, 50 LL steps per HL decision."""
  arms = tuple(_train(f"k{k}", "ant", ANT, "--k", str(k), "--blocks-per-rollout", str(b))
               for k, b in K_BLOCKS)
  return Study("fig5-k",
               "Figure 5: LL steps per HL decision (k) on the ant, the rollout kept at 40-50 "
               "steps per env; each k against the default k=10.", arms,
               tuple(Comparison(a.name, "k10") for a in arms if a.name != "k10"), EVAL_25)


METRICS = ("projection", "cosine", "euclidean")


def fig7_metric() -> Study:
  """The ant with each of the guiding reward's quasi-metrics (appendix D)."""
  arms = tuple(_train(m, "ant", ANT, "--guide-metric", m) for m in METRICS)
  return Study("fig7-metric",
               "Figure 7: the guiding reward's quasi-metric on the ant (projection, the "
               "default, cosine, euclidean); each against projection.", arms,
               tuple(Comparison(m, "projection") for m in METRICS[1:]), EVAL_25)


BLOCK = ("--ll-discount-mode", "block")
"""The LL's discount cut at every subgoal boundary: sources whose HL uses 5-7 directions."""

PROGRESS = ("--guide-form", "progress")
"""The guiding reward paid per step for that step's own progress along the subgoal."""
FROZEN_FRESH = ("--hl", "frozen", "--ll", "fresh")
"""A transfer's modes: the source's HL frozen, a fresh LL."""
FINETUNE_FRESH = ("--hl", "finetune", "--ll", "fresh")
"""A transfer's modes: the source's HL trained on, a fresh LL."""

SCRIPTED = ("--agent", "hrl-scripted")
"""The hand-written HL that steers to the next wall's gap (`hrljax.hrl.scripted`) over a fresh
LL: what a frozen HL that navigates could give the new body at best."""

SOFT_BOUNDARY = ("--ll-boundary-discount", "0.5")
"""Block mode's discount across a subgoal boundary halved instead of cut."""
FALL_REWARD = "-1.0"
"""The LL's reward on falling in `transfer-ant-ll`: about eight blocks' guiding reward of an ant
walking at 0.5 m/s along its subgoal."""
EXPLORE = ("--hl.entropy-cost", "0.05", "--hl.entropy-cost-final", "0.001")
"""The HL's entropy bonus falling from 0.05 after its warm-up to 0.001 at the run's end."""
LONG_BLOCKS = ("--k", "20", "--blocks-per-rollout", "2")
"""Subgoals of 1 s (20 LL steps) instead of 0.5 s, the rollout kept at 40 steps per env."""
NO_FALL_REWARD = ("--ll-fall-reward", "0")
"""No cost of falling: what a ball -> ant transfer's LL ran with before
`hrljax.transfer.FALLING_LL` became its default, pinned in the arms recorded that way."""
SOFT_K20_LL = (*PROGRESS, *BLOCK, *SOFT_BOUNDARY)
"""The soft source's LL settings, pinned in a transfer to a body that can fall (which would
otherwise take `hrljax.transfer.FALLING_LL`'s)."""
SOFT_K20 = (*SOFT_K20_LL, *EXPLORE, *LONG_BLOCKS)
"""`hl-navigation`'s soft source: 1 s blocks, the boundary's discount halved, progress guide,
falling HL entropy bonus."""
SOFT_K20_ANT = ("--ll-fall-reward", FALL_REWARD)
"""What the ant's LL adds to `SOFT_K20`: the cost of falling."""
SCRIPTED_SOFT_K20 = (*SOFT_K20_LL, *LONG_BLOCKS)
"""`SOFT_K20`'s LL settings without its HL entropy schedule, for the scripted HL (it has none
to train)."""
ANT_WARMUP = ("--hl-warmup-steps", "20000000")
"""The HL not updated for the first 20M env steps (the default's 5M): the ant from scratch's HL
settled on one direction by 8M on the GPU, while its LL walked 1.6 m
(results/ball-to-ant-gpu-h100-2026-12-23, seed 0); held back, its near-uniform subgoals train
the LL on every direction first, as a ball HL's varied subgoals do in the transfer. An arm for
the full arena: within the short arena's 3M env steps the HL never trains. Measured
(results/ball-to-ant-warmup-gpu-h200-2026-12-23): the LL learned to follow them, and the HL
still settled on east within about 50 updates of starting; never 50% in 60M."""
HL_FLOOR = ("--hl.entropy-floor", "1.0")
"""The HL's entropy held near 1 nat (of 2.08 for 8 subgoals) by a squared-shortfall cost: the
ant from scratch's HL fell from 1.8 to 0.3 nats within 50 updates under an entropy cost of 0.01
or 0.05, and settled on east (results/ball-to-ant-warmup-gpu-h200-2026-12-23)."""
HL_HORIZON = ("--hl.discount", "0.99")
"""The HL's discount per 0.5 s block 0.99 instead of 0.97 (a horizon of 50 s, the whole episode,
instead of 16.5 s): the ant walks about 5 m in 16.5 s, so the HL's east pays until the first
wall within that horizon, and turning to the gap pays only beyond it."""
EPISODE_LL = ("--ll-discount-mode", "constant", "--ll-boundary-discount", "0",
              "--guide-form", "average")
"""The default LL under the soft source's HL: its discount runs over the whole episode, so that
a fall costs the LL every later guiding reward, and its guiding reward is Eq. (1). On the GPU
(results/transfer-ant-ll-gpu-h200-2026-12-22) the soft settings' ant LLs ended 84-98% of their
held-out episodes by leaping above 1 m or flipping, under every HL."""


def transfer_ant_ll() -> Study:
  """Why the ant's LL under the ball's frozen HL stalls (issue: transfer that works): the LL's
  reward form, its discount and a cost of falling, each arm a fresh ant LL under a frozen ball
  HL; and under the scripted HL, which navigates by construction."""
  arms = (_train("source", "ball", BALL, *CONSTANT),
          _train("source-block", "ball", BALL, *CONSTANT, *BLOCK),
          _train("scratch", "ant", ANT_DESTINATION),
          _train("scripted", "ant", ANT_DESTINATION, *SCRIPTED),
          _transfer("frozen", "source", "ball", "ant", ANT_DESTINATION, *FROZEN_FRESH,
                    *NO_FALL_REWARD),
          _transfer("frozen-progress", "source", "ball", "ant", ANT_DESTINATION, *FROZEN_FRESH,
                    *PROGRESS, *NO_FALL_REWARD),
          _transfer("frozen-block", "source-block", "ball", "ant", ANT_DESTINATION, *FROZEN_FRESH,
                    *BLOCK, *NO_FALL_REWARD),
          _transfer("frozen-block-fall", "source-block", "ball", "ant", ANT_DESTINATION,
                    *FROZEN_FRESH, *BLOCK, "--ll-fall-reward", FALL_REWARD),
          _transfer("frozen-soft-fall", "source-block", "ball", "ant", ANT_DESTINATION,
                    *FROZEN_FRESH, *BLOCK, *SOFT_BOUNDARY, "--ll-fall-reward", FALL_REWARD))
  soft = (_train("source-soft-k20", "ball", BALL, *SOFT_K20),
          _transfer("frozen-soft-k20-fall", "source-soft-k20", "ball", "ant", ANT_DESTINATION,
                    *FROZEN_FRESH, *SOFT_K20_LL, *SOFT_K20_ANT),
          _train("scratch-soft-k20-fall", "ant", ANT_DESTINATION, *SOFT_K20, *SOFT_K20_ANT),
          _train("scripted-soft-k20-fall", "ant", ANT_DESTINATION, *SCRIPTED, *SCRIPTED_SOFT_K20,
                 *SOFT_K20_ANT))
  episode = (_transfer("frozen-soft-k20-episode", "source-soft-k20", "ball", "ant",
                       ANT_DESTINATION, *FROZEN_FRESH, *EPISODE_LL, *SOFT_K20_ANT),
             _transfer("finetuned-soft-k20-episode", "source-soft-k20", "ball", "ant",
                       ANT_DESTINATION, *FINETUNE_FRESH, *EPISODE_LL, *SOFT_K20_ANT),
             _train("scratch-soft-k20-episode", "ant", ANT_DESTINATION, *SOFT_K20, *EPISODE_LL,
                    *SOFT_K20_ANT),
             _train("scripted-k20-episode", "ant", ANT_DESTINATION, *SCRIPTED, *LONG_BLOCKS,
                    *SOFT_K20_ANT),
             _train("scratch-fall", "ant", ANT_DESTINATION, *SOFT_K20_ANT),
             _train("scratch-fall-warmup", "ant", ANT_DESTINATION, *SOFT_K20_ANT, *ANT_WARMUP),
             _train("scratch-fall-floor", "ant", ANT_DESTINATION, *SOFT_K20_ANT, *HL_FLOOR),
             _train("scratch-fall-horizon", "ant", ANT_DESTINATION, *SOFT_K20_ANT, *HL_HORIZON))
  return Study("transfer-ant-ll",
               "Ball -> ant with a frozen HL: the scripted HL that steers to the gaps (can the "
               "ant LL follow an HL that navigates, and does it beat scratch?); the default "
               "mode; the same with the ant LL's "
               "guiding reward paid per step's progress; a block-mode source and LL "
               "(the measured lunge-and-fall); the same with falling costing the LL; and a "
               "soft boundary (gamma^L x 0.5 across subgoals) with that cost; each against "
               "the ant from scratch. Then the HL of hl-navigation's soft 1 s source (the one "
               "that navigates a fresh damaged-ball LL on the CPU) over a fresh ant LL that "
               "pays for falling, against the ant from scratch with the same settings, and the "
               "scripted HL over an ant LL with those settings. Last, the same three with the "
               "default LL (its discount over the whole episode, Eq. (1)'s guiding reward) "
               "under the 1 s subgoals: does a fall that costs every later reward stop the "
               "ant LL's leaps and flips? And that soft HL finetuned instead of frozen over "
               "the same LL. And the ant from scratch with the default settings but for that "
               "cost of falling: does the transferred arm owe its lead to the fall reward? And "
               "that ant with its HL held back for the first 20M env steps, so that its LL "
               "learns every direction before the HL settles on one; or with its HL's entropy "
               "held near 1 nat; or with its HL's horizon the whole episode.",
               (*arms, *soft, *episode),
               (*(Comparison(a.name, "scratch") for a in (*arms[3:], *soft[1:], *episode)),
                Comparison("frozen-soft-k20-fall", "scratch-soft-k20-fall"),
                Comparison("scripted-soft-k20-fall", "scratch-soft-k20-fall"),
                Comparison("frozen-soft-k20-episode", "scratch-soft-k20-episode"),
                Comparison("scripted-k20-episode", "scratch-soft-k20-episode"),
                Comparison("frozen-soft-k20-episode", "frozen-soft-k20-fall"),
                Comparison("finetuned-soft-k20-episode", "frozen-soft-k20-episode"),
                Comparison("frozen-soft-k20-episode", "scratch-fall"),
                Comparison("frozen-soft-k20-episode", "scratch-fall-warmup"),
                Comparison("frozen-soft-k20-episode", "scratch-fall-floor"),
                Comparison("frozen-soft-k20-episode", "scratch-fall-horizon")), EVAL_25)


ANT_VIA_BALL = {"short": 3_000_000, "full": 100_000_000}
"""The ant source made from the ball: the finetuned ball -> ant arm ended at 93 / 32 / 82% at
60M (results/ball-to-ant-gpu-h100-2026-12-23, still rising); issue 18 asks >= 80% on every
member."""


GOAL_BOOTSTRAP = ("--ll-goal", "bootstrap")
"""The LL's return goes on where the episode ends at the goal. Under the default 'terminal',
members 0 and 3 of the via-ball ant source fell from 91-93% held-out success at 57-66M to 12-72%
and 36-95% while their falls stayed at 3-11% and their x reached at 45-47 m: the ants stopped short
of the goal line (results/ant-source-via-ball-gpu-h200-2026-12-24)."""
HL_GOAL_REWARD = ("--hl-goal-reward", "100")
"""A reward of 100 (five metres' worth of x velocity) for the HL in the block that reaches the
goal. Member 0 of the via-ball ant source parked with an LL that crosses: forced to east past
x 45 m it finished 93% of held-out episodes against 66% as trained
(results/ant-source-via-ball-gpu-h200-2026-12-24/east_probe.txt); the ball's learning was the
same with it (results/hl-goal-ball-cpu-short-2026-12-24)."""
CONTINUED = {"short": 1_000_000, "full": 20_000_000}
"""The via-ball ant source trained on with both levels finetuned."""


def fig4_damaged_ant_via_ball() -> Study:
  """`fig4-damaged-ant` with an ant source that learns: the ant from scratch never passes 50% in
  80M (its HL settles on east, results/ball-to-ant-warmup-gpu-h200-2026-12-23), so the ant source
  is the soft ball source's HL finetuned over a fresh ant LL (`transfer-ant-ll`'s
  `finetuned-soft-k20-episode`, to 100M). Two of the first such source's five ants stopped
  short of the goal line, one held back by its LL, one by its HL, so the source is made again
  with the LL's return going on at the goal, and with that and a reward for the HL at the line;
  the HL of the last moves to each welded ant, frozen or finetuned, over a fresh LL, against
  that body from scratch (`fig4-damaged-ant`'s arms). That last source ran to 71.43M of its
  100M (seeds 0-2, every member >= 80% from 53.25M on); its transfer-only copy, which `--unpack`
  restores and the damaged ants take as it is, is
  results/ant-source-hl-reward-gpu-h100-2026-12-24."""
  damaged, comparisons = _damaged_ants("source-goal-bootstrap-hl-reward")
  arms = (_train("ball-source", "ball", SOFT_SOURCE, *SOFT_K20),
          _transfer("source", "ball-source", "ball", "ant", ANT_VIA_BALL, *FINETUNE_FRESH,
                    *EPISODE_LL, *SOFT_K20_ANT), *damaged,
          *(_transfer(f"continued{suffix}", "source", "ant", "ant", CONTINUED, "--hl",
                      "finetune", "--ll", "finetune", *flags)
            for suffix, flags in (("", ()), ("-goal-bootstrap", GOAL_BOOTSTRAP))),
          _transfer("source-goal-bootstrap", "ball-source", "ball", "ant", ANT_VIA_BALL,
                    *FINETUNE_FRESH, *EPISODE_LL, *SOFT_K20_ANT, *GOAL_BOOTSTRAP),
          _transfer("source-goal-bootstrap-hl-reward", "ball-source", "ball", "ant",
                    ANT_VIA_BALL, *FINETUNE_FRESH, *EPISODE_LL, *SOFT_K20_ANT, *GOAL_BOOTSTRAP,
                    *HL_GOAL_REWARD))
  return Study("fig4-damaged-ant-via-ball",
               "Figure 4 (middle) with an ant source that learns: the soft ball source's HL "
               "finetuned over a fresh ant LL is the ant source, made with its LL's return "
               "ending at the goal line or going on there, and going on there with a reward "
               "for the HL at the line; the HL of the third moved to ants with legs welded (3, "
               "2, 1 left), frozen or finetuned, each with a fresh LL, against each body from "
               "scratch. And the first source trained on for 20M env steps with its LL's "
               "return going on at the goal or not.", arms,
               (*comparisons, Comparison("continued-goal-bootstrap", "continued"),
                Comparison("source-goal-bootstrap", "source"),
                Comparison("source-goal-bootstrap-hl-reward", "source-goal-bootstrap")), EVAL_25)


HL_SOURCES = (("source", ()), ("source-progress", PROGRESS), ("source-explore", EXPLORE),
              ("source-block-explore", (*PROGRESS, *BLOCK, *EXPLORE)),
              ("source-block-k20-explore", (*PROGRESS, *BLOCK, *EXPLORE, *LONG_BLOCKS)),
              ("source-soft-k20-explore", SOFT_K20), ("source-floor", HL_FLOOR))
"""The ball sources of `hl-navigation`: the constant settings (`CONSTANT`), then one change,
three, four, or five (the fifth: the LL's discount across a subgoal boundary halved instead of
cut); and the constant settings with the HL's entropy held near 1 nat (`HL_FLOOR`)."""


def hl_navigation() -> Study:
  """Which ball source learns fast and hands a new LL an HL that navigates (issue: transfer that
  works): each source's own learning, and its HL frozen over a fresh damaged-ball LL."""
  sources = tuple(_train(name, "ball", BALL, *CONSTANT, *flags) for name, flags in HL_SOURCES)
  moved = tuple(_transfer(f"frozen-{name}", name, "ball", "damaged-ball", DAMAGED_BALL,
                          *FROZEN_FRESH) for name, _ in HL_SOURCES)
  scratch = _train("scratch", "damaged-ball", DAMAGED_BALL, *CONSTANT)
  soft_scratch = _train("scratch-soft-k20-explore", "damaged-ball", DAMAGED_BALL, *SOFT_K20)
  scripted = _train("scripted", "damaged-ball", DAMAGED_BALL, *CONSTANT, *SCRIPTED)
  soft_finetune = _transfer("finetune-source-soft-k20-explore", "source-soft-k20-explore",
                            "ball", "damaged-ball", DAMAGED_BALL, *FINETUNE_FRESH)
  return Study("hl-navigation",
               "Ball sources with the guiding reward paid per step's progress, with a falling "
               "HL entropy bonus, and both with block-mode LL discounting (0.5 s or 1 s "
               "subgoals), against the constant settings; each source's HL frozen over a fresh "
               "damaged-ball LL against the damaged ball from scratch, and the scripted HL "
               "that steers to the gaps over a fresh damaged-ball LL (the best a frozen HL "
               "could do); the soft source's settings from scratch on the damaged ball (does "
               "its transfer owe its speed to the HL or to the LL's settings?); and that "
               "source's HL finetuned instead of frozen over a fresh damaged-ball LL; and "
               "the constant settings with the HL's entropy held near 1 nat.",
               (*sources, scratch, soft_scratch, scripted, *moved, soft_finetune),
               (*(Comparison(a.name, "source") for a in sources[1:]),
                Comparison("scripted", "scratch"),
                *(Comparison(m.name, "scratch") for m in moved),
                Comparison("frozen-source-soft-k20-explore", soft_scratch.name),
                Comparison(soft_finetune.name, soft_scratch.name),
                Comparison(soft_finetune.name, "frozen-source-soft-k20-explore")), EVAL_10)


STUDIES = {s.name: s for s in (fig4_damaged_ball(), fig4_damaged_ant(), fig4_ball_to_ant(),
                               fig3(), fig5_k(), fig7_metric(), transfer_ant_ll(),
                               hl_navigation(), fig4_damaged_ant_via_ball())}
"""Every study by name."""
