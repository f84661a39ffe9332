"""Behaviour-learner throughput: env steps/s of whole PPO updates (rollout + GAE + epochs).

    python benchmarks/behavior_throughput.py [--maps 5m_vs_6m,9m_vs_10m] [--envs 128]

Rows, each in its own process pinned to one core, same env count and chunk length:

- ``reference``: JaxMARL's MAPPO recipe for SMAX as its public baseline describes it
  (re-implemented here, no code of it is copied): flat observations with a one-hot agent
  id, a GRU-128 actor (Dense 128 -> GRU 128 -> Dense 128 -> logits) and a GRU-128 critic
  on the world state with the agent id, 128 environments x 128 steps with jaxmarl's own
  auto-resetting ``step``, 4 epochs x 4 minibatches of whole per-agent sequences.
- ``ours mappo``: :mod:`hissd.behavior.ppo` with the MAPPO-size agent (entity-token
  Deep-Sets actor, width 128, entity width 32; world-state critic), 4 x 4 epochs.
- ``ours mat``: the MAT agent (width 64), the learner's default 5 epochs x 2 minibatches.

The first two calls compile (and warm up); the third is timed. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import jax
import jax.numpy as jnp

UPDATES_PER_CALL = 1


# ------------------------------------------------------------------- the reference recipe
def reference_train(map_name: str, num_envs: int, steps: int):
    """``(train(state), state)`` of the reference MAPPO recipe (see the module docstring)."""
    import flax.linen as nn
    import optax

    from hissd.envs.maps import get_map
    from hissd.envs.smax import SmaxTask

    env = SmaxTask(get_map(map_name)).env
    agents = env.agents
    k = len(agents)
    num_actions = env.action_space(agents[0]).n
    ids = jnp.eye(k)

    class Cell(nn.Module):
        """GRU step that zeroes the hidden state where an episode starts."""

        @nn.compact
        def __call__(self, carry, inputs):
            xt, reset = inputs
            carry = jnp.where(reset[:, None], jnp.zeros_like(carry), carry)
            return nn.GRUCell(128)(carry, xt)

    class GRUNet(nn.Module):
        """Dense 128 -> GRU 128 over time -> Dense 128 -> ``out``; inputs ``[T, B, ...]``."""

        out: int

        @nn.compact
        def __call__(self, h, x, resets):
            x = nn.relu(nn.Dense(128)(x))
            gru = nn.scan(Cell, variable_broadcast="params", split_rngs={"params": False})()
            h, y = gru(h, (x, resets))
            y = nn.relu(nn.Dense(128)(y))
            return h, nn.Dense(self.out)(y)

    actor, critic = GRUNet(num_actions), GRUNet(1)
    actors = num_envs * k

    def observe(obs):
        flat = jnp.stack([obs[a] for a in agents], 1)  # [N, K, obs]
        world = jnp.broadcast_to(obs["world_state"][:, None], (num_envs, k,
                                                               obs["world_state"].shape[-1]))
        idk = jnp.broadcast_to(ids, (num_envs, k, k))
        return (jnp.concatenate([flat, idk], -1).reshape(actors, -1),
                jnp.concatenate([world, idk], -1).reshape(actors, -1))

    key = jax.random.PRNGKey(0)
    key, reset_key, ka, kc = jax.random.split(key, 4)
    obs, env_state = jax.vmap(env.reset)(jax.random.split(reset_key, num_envs))
    o, w = observe(obs)
    h0 = jnp.zeros((actors, 128))
    no = jnp.zeros((1, actors), bool)
    params = {"actor": actor.init(ka, h0, o[None], no), "critic": critic.init(kc, h0, w[None], no)}
    tx = optax.chain(optax.clip_by_global_norm(0.25), optax.adam(2e-3, eps=1e-5))
    state = dict(params=params, opt=tx.init(params), env=env_state, obs=obs, done=no[0],
                 ha=h0, hc=h0, key=key)  # fmt: skip

    def step(carry, _):
        s = carry
        key, ak, sk = jax.random.split(s["key"], 3)
        o, w = observe(s["obs"])
        avail = jax.vmap(env.get_avail_actions)(s["env"])
        avail = jnp.stack([avail[a] for a in agents], 1).reshape(actors, -1)
        ha, logits = actor.apply(s["params"]["actor"], s["ha"], o[None], s["done"][None])
        logits = jnp.where(avail, logits[0], -1e10)
        action = jax.random.categorical(ak, logits)
        logp = jax.nn.log_softmax(logits)[jnp.arange(actors), action]
        hc, value = critic.apply(s["params"]["critic"], s["hc"], w[None], s["done"][None])
        acts = action.reshape(num_envs, k)
        obs, env_state, reward, dones, _ = jax.vmap(env.step)(
            jax.random.split(sk, num_envs), s["env"], {a: acts[:, i] for i, a in enumerate(agents)}
        )
        done = jnp.broadcast_to(dones["__all__"][:, None], (num_envs, k)).reshape(actors)
        r = jnp.stack([reward[a] for a in agents], 1).reshape(actors)
        out = dict(o=o, w=w, avail=avail, a=action, logp=logp, v=value[0, :, 0], r=r,
                   done=done, start=s["done"])  # fmt: skip
        return {**s, "env": env_state, "obs": obs, "done": done, "ha": ha, "hc": hc,
                "key": key}, out  # fmt: skip

    def loss(params, mb, h_a, h_c):
        _, logits = actor.apply(params["actor"], h_a, mb["o"], mb["start"])
        logits = jnp.where(mb["avail"], logits, -1e10)
        logp = jnp.take_along_axis(jax.nn.log_softmax(logits), mb["a"][..., None], -1)[..., 0]
        ratio = jnp.exp(logp - mb["logp"])
        adv = (mb["adv"] - mb["adv"].mean()) / (mb["adv"].std() + 1e-8)
        pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 0.8, 1.2) * adv).mean()
        _, v = critic.apply(params["critic"], h_c, mb["w"], mb["start"])
        return pg + 0.5 * 0.5 * ((v[..., 0] - mb["ret"]) ** 2).mean()

    def update(s, _):
        h_a0, h_c0 = s["ha"], s["hc"]
        s, traj = jax.lax.scan(step, s, None, length=steps)
        _, last_v = critic.apply(s["params"]["critic"], s["hc"], observe(s["obs"])[1][None],
                                 s["done"][None])  # fmt: skip

        def back(carry, x):
            gae_, nv = carry
            d = x["r"] + 0.99 * nv * (1 - x["done"]) - x["v"]
            gae_ = d + 0.99 * 0.95 * (1 - x["done"]) * gae_
            return (gae_, x["v"]), gae_

        _, adv = jax.lax.scan(back, (jnp.zeros(actors), last_v[0, :, 0]), traj, reverse=True)
        traj = {**traj, "adv": adv, "ret": adv + traj["v"]}

        def epoch(carry, k_):
            perm = jax.random.permutation(k_, actors).reshape(4, -1)

            def mb_step(carry, idx):
                params, opt = carry
                mb = jax.tree.map(lambda x: x[:, idx], traj)
                g = jax.grad(loss)(params, mb, h_a0[idx], h_c0[idx])
                upd, opt = tx.update(g, opt, params)
                return (optax.apply_updates(params, upd), opt), None

            return jax.lax.scan(mb_step, carry, perm)[0], None

        key, pk = jax.random.split(s["key"])
        (params, opt), _ = jax.lax.scan(epoch, (s["params"], s["opt"]), jax.random.split(pk, 4))
        return {**s, "params": params, "opt": opt, "key": key}, None

    def train(s):
        return jax.lax.scan(update, s, None, length=UPDATES_PER_CALL)[0]

    return jax.jit(train), state


# ------------------------------------------------------------------------------ measuring
def ours_train(map_name: str, agent: str, num_envs: int, steps: int):
    from hissd.behavior.ppo_config import PPOConfig, agent_for
    from hissd.behavior.ppo_update import init_state, make_train
    from hissd.envs.smax import SmaxTask

    settings = (dict(hidden=128, entity_width=32, epochs=4, minibatches=4) if agent == "mappo"
                else dict(hidden=64, entity_width=32, epochs=5, minibatches=2))  # fmt: skip
    config = PPOConfig(map=map_name, agent=agent, num_envs=num_envs, rollout_steps=steps,
                       **settings)  # fmt: skip
    task = SmaxTask(map_name)
    learner = agent_for(config)
    fn = make_train(config, task, learner)
    return (lambda s: fn(s, UPDATES_PER_CALL)[0]), init_state(config, task, learner)


def run_one(learner: str, map_name: str, num_envs: int, steps: int) -> dict:
    if learner == "reference":
        train, state = reference_train(map_name, num_envs, steps)
    else:
        train, state = ours_train(map_name, learner.split()[-1], num_envs, steps)
    start = time.perf_counter()
    state = jax.block_until_ready(train(state))
    compile_s = time.perf_counter() - start
    state = jax.block_until_ready(train(state))
    start = time.perf_counter()
    jax.block_until_ready(train(state))
    seconds = time.perf_counter() - start
    env_steps = UPDATES_PER_CALL * num_envs * steps
    return dict(learner=learner, map=map_name, envs=num_envs, steps=steps,
                compile_s=compile_s, s_per_update=seconds / UPDATES_PER_CALL,
                env_steps_per_s=env_steps / seconds)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default="5m_vs_6m,9m_vs_10m")
    parser.add_argument("--learners", default="reference,ours mappo,ours mat")
    parser.add_argument("--envs", type=int, default=128)
    parser.add_argument("--steps", type=int, default=128)
    parser.add_argument("--core", type=int, default=0, help="core every measurement is pinned to")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        learner, map_name = args.one.split("|")
        print(json.dumps(run_one(learner, map_name, args.envs, args.steps)))
        return
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, jax {jax.__version__} on "
          f"{jax.default_backend()}; each row one process pinned to core {args.core}")
    print("| learner | map | envs x steps | compile s | s / update | env steps/s | "
          "10 M steps |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for map_name in args.maps.split(","):
        for learner in args.learners.split(","):
            out = subprocess.run(
                ["taskset", "-c", str(args.core), sys.executable, __file__, "--one",
                 f"{learner}|{map_name}", "--envs", str(args.envs), "--steps", str(args.steps)],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            r = json.loads(out.stdout.strip().splitlines()[-1])
            hours = 1e7 / r["env_steps_per_s"] / 3600
            print(f"| {learner} | {map_name} | {args.envs} x {args.steps} | {r['compile_s']:.0f} "
                  f"| {r['s_per_update']:.2f} | {r['env_steps_per_s']:,.0f} | {hours:.1f} h |",
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
