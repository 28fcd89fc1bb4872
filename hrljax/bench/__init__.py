"""Throughput benchmark (`python -m hrljax.bench`, `make bench`).

Measures, in env steps per second after compilation: the bare walker on a flat floor
(`floor`), the walls-corridor physics alone (a), the full env step with rays and minimap (b), the
full HRL training step (c) and Brax's PPO on the same env (d); prints the ratios (b)/(a),
(c)/(a), (c)/(d) and (a)/floor against their targets and writes JSON and markdown. With
`--populations 1 5`, (c) is measured for populations of P members x E envs in one jitted step
(env steps/s over all members and per member, compile time, memory per member, P=5 over P=1);
`--population-search N` doubles P until the device runs out of memory.

Modules: `config` (flags), `timing` (compile, warm up, time), `floor` (the reference model),
`rollouts` (the timed functions of floor, (a), (b)), `brax_peer` (the Brax adapter and the
jax compatibility shim), `report` (ratios, JSON, markdown), `cli` (the entry point).
`experiments/gpu_bench.sh` runs the full-size GPU benchmark (ball and ant, and a sweep).
"""
