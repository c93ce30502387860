"""Episodes per second from Python, side by side in one run, and the ask/tell overhead.

    python python/benches/bench_env.py [--episodes 1000] [--threads N]

1. `ReachEnv.evaluate` on 1,000 episodes, Rapier and analytic backends (all cores, GIL released),
   reported per core.
2. The reference: a Python loop stepping MuJoCo (`pip install mujoco`; skipped when missing) on
   the same 3-link arm (loaded from the same URDF), PD tracking (Kp 200, Kd 20) of a 100-step,
   10 ms joint trajectory, one core. It computes no DMP and no reward, so it is a lower bound
   on the cost of the crate's episode in such a loop.
3. `opt.ask` + `opt.tell` for 1,000 samples, K = 10, 15-D actions, against the Rust update
   alone (the update's own wall time, measured inside `tell` around the crate's
   `AskTell::tell`): the overhead is everything else, drawing the actions included, split
   into the ask and the rest of tell.
"""

import argparse
import os
import pathlib
import time

import numpy as np

import versatile

ROOT = pathlib.Path(__file__).resolve().parents[2]
parser = argparse.ArgumentParser()
parser.add_argument("--episodes", type=int, default=1000)
parser.add_argument("--repeats", type=int, default=5)
args = parser.parse_args()
cores = len(os.sched_getaffinity(0))


def best_of(f, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return min(times)


print(f"{cores} cores\n")
rng = np.random.default_rng(0)
for backend in ("rapier", "analytic"):
    env = versatile.ReachEnv(backend=backend)
    contexts = env.sample_contexts(args.episodes, seed=1)
    actions = rng.normal(0, 100, size=(args.episodes, env.action_dim))
    env.evaluate(contexts[:10], actions[:10])  # warm the simulators
    t = best_of(lambda: env.evaluate(contexts, actions), args.repeats)
    rate = args.episodes / t
    print(f"ReachEnv.evaluate {backend:8s}: {rate:10.0f} episodes/s, {rate / cores:10.0f} per core")

try:
    import mujoco
except ImportError:
    mujoco = None
if mujoco is None:
    print("MuJoCo Python loop      : skipped (pip install mujoco)")
else:
    import re

    # MuJoCo needs positive principal inertias: the thin rods' ixx = 0 about their own axis
    # becomes 1e-6 kg m², which no rotation about the joints' z axes sees. Its soft joint-limit
    # constraints are unstable at a 10 ms step (time constant 0.02 s < 2 dt), so the joints are
    # continuous here; no contacts, no gravity, as in the crate's episode. The PD's damping is
    # MuJoCo's joint damping, integrated implicitly (implicitfast): an explicit −Kd q̇ at 10 ms
    # diverges on this arm, while the crate's motors are implicit too.
    urdf = (ROOT / "robots" / "planar_3link.urdf").read_text().replace('ixx="0"', 'ixx="1e-6"')
    urdf = re.sub(r"<limit [^>]*/>", '<limit effort="10000" velocity="100"/>', urdf)
    urdf = urdf.replace('type="revolute"', 'type="continuous"')
    model = mujoco.MjModel.from_xml_string(urdf)
    model.opt.timestep = 0.01
    model.opt.gravity[:] = 0
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    kp, kd = 200.0, 20.0
    model.dof_damping[:] = kd
    data = mujoco.MjData(model)
    target = np.linspace(0, 1, 101)[:, None] * np.array([0.5, -0.3, 0.2])
    target_velocity = np.gradient(target, 0.01, axis=0)

    def episode():
        mujoco.mj_resetData(model, data)
        for k in range(100):
            data.qfrc_applied[:3] = kp * (target[k + 1] - data.qpos[:3]) + kd * target_velocity[k + 1]
            mujoco.mj_step(model, data)
        assert abs(data.qpos[0] - target[-1, 0]) < 0.1, "the MuJoCo loop must track its target"

    n = 200
    t = best_of(lambda: [episode() for _ in range(n)], 3)
    print(f"MuJoCo Python loop      : {n / t:10.0f} episodes/s on one core")

opt = versatile.LHiREPS(action_dim=15, options=10, variant="em", seed=1, init_mean_low=-1, init_mean_high=1)
targets = rng.uniform(-1, 1, size=(3, 15))


def reward(a):
    return -np.min(((a[:, None, :] - targets[None]) ** 2).sum(axis=2), axis=1)


actions, _ = opt.ask(1000)
opt.tell(actions, reward(actions))
asks, tells, updates = [], [], []
for _ in range(30):
    start = time.perf_counter()
    actions, _ = opt.ask(1000)
    asked = time.perf_counter()
    r = reward(actions)  # the user's reward: not part of the overhead
    told = time.perf_counter()
    opt.tell(actions, r)
    done = time.perf_counter()
    asks.append(asked - start)
    tells.append(done - told)
    updates.append(opt._opt.last_update_seconds)
ask_ms, tell_ms, rust_ms = (np.median(x) * 1e3 for x in (asks, tells, updates))
py_ms = ask_ms + tell_ms
print(f"\nLHiREPS-EM K=10, 1000 samples, 15-D (medians of 30): ask {ask_ms:.3f} ms + tell "
      f"{tell_ms:.3f} ms = {py_ms:.3f} ms; the Rust update inside tell {rust_ms:.3f} ms: "
      f"overhead {100 * (py_ms - rust_ms) / rust_ms:.1f} % (ask {100 * ask_ms / rust_ms:.1f} %, "
      f"the rest of tell {100 * (tell_ms - rust_ms) / rust_ms:.1f} %)")
