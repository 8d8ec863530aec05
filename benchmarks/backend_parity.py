"""Backend parity: the same scripted grasps, from the same initial states, in PyBullet and in SAPIEN.

    python benchmarks/backend_parity.py make     # fixed states + grasps -> results/backend_parity/trials.json
    python benchmarks/backend_parity.py run      # both backends, both executor modes -> results/backend_parity/outcomes-*.jsonl
    python benchmarks/backend_parity.py report   # agreement, confusion tables -> results/backend_parity.json
    python benchmarks/backend_parity.py widths   # where the pads stop on lone objects -> .../finger_widths.json
    python benchmarks/backend_parity.py pregrasp # the pre-grasp test with a pad inside an object -> .../pregrasp_check.json

``make`` lays out the delicate suite's scenes 0-4 under seeds 0..S-1 (settled once, by PyBullet, as
``grasp-bench evaluate`` would; their object poses are stored exactly), renders the first frame of each
and asks ``oracle`` and ``antipodal`` for grasps; of each policy's ranking it keeps the first grasps the
FR3 can execute (table clearance and IK, the executor's own filter), at most two per object. Every trial
is one such grasp, executed alone (a one-row GraspSet) in a fresh world of each backend populated with the
stored poses, in both executor modes: ``arm`` (the FR3) and ``floating`` (the free hand). The filter and
the IK are backend-free, so both engines run the same TCP path; only the physics differs.

``run --backend B --mode M`` runs one cell (resumable: trials already in the file are skipped), so the
cells can go in parallel processes. ``report`` pairs the rows by trial and mode. ``run ... --variant V``
reruns a cell with one named change of its physics or executor settings (``VARIANTS``: object inertias,
phase durations, solver iterations, or the defaults again for timing), into ``variants/``; ``report`` sets
each against the same cell's default rows and the other engine's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "backend_parity"
TRIALS = OUT / "trials.json"
MODES = ("arm", "floating")
BACKENDS = ("pybullet", "sapien")
POLICIES = ("oracle", "antipodal")


# -- make ------------------------------------------------------------------------------------------
def _nearest_object(point_world: np.ndarray, world) -> int:
    """Scene index of the object whose surface is nearest a world point (the grasp centre): the object
    a grasp is aimed at, for policies that do not name one (antipodal's object_id is -1)."""
    import open3d as o3d

    best, best_d = -1, np.inf
    for i in world.object_indices:
        mesh = world._visual_mesh(world.object_spec(i))
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
                            o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
        T = np.linalg.inv(world.object_pose(i))
        local = (T[:3, :3] @ point_world + T[:3, 3]).astype(np.float32)[None]
        d = float(scene.compute_distance(o3d.core.Tensor(local)).numpy()[0])
        if d < best_d:
            best, best_d = i, d
    return best


def _feasible_grasps(grasps, T_world_camera, executor, world, per_policy: int, per_object: int) -> list[tuple[int, int]]:
    """(rank, target object) of the first grasps (best first) the arm-mode filter accepts on their own,
    at most ``per_object`` aimed at each object and ``per_policy`` in all."""
    desc = executor.robot.description
    order = np.argsort(-grasps.scores, kind="stable")
    kept, per = [], Counter()
    for rank in order:
        one = grasps[[int(rank)]]
        target = int(one.object_ids[0])
        if target < 0:
            target = _nearest_object(one.transformed(T_world_camera).translations[0], world)
        if per[target] >= per_object:
            continue
        candidate, _ = executor.filter.best(one, T_world_camera, desc.fingertip_below_tcp_m, 2 * desc.finger_max_m)
        if candidate is None:
            continue
        kept.append((int(rank), target))
        per[target] += 1
        if len(kept) == per_policy:
            break
    return kept


def make(seeds: int, per_policy: int, per_object: int) -> None:
    from grasp_bench.envs.clutter_clear import ClutterClearEnv
    from grasp_bench.observation import Observation
    from grasp_bench.policies.registry import make_policy
    from grasp_bench.seeding import env_reset_seed

    env = ClutterClearEnv(suite="delicate", privileged=True)  # PyBullet settles: the benchmark's scenes
    policies = {name: make_policy(name) for name in POLICIES}
    trials, states = [], []
    for seed in range(seeds):
        for scene in range(5):
            obs, info = env.reset(seed=env_reset_seed("delicate", scene, seed), options={"scene": scene})
            world = env._world
            state = {"state": len(states), "scene": scene, "seed": seed,
                     "objects": [{"index": i, "name": world.object_spec(i).name,
                                  "T_world_object": world.object_pose(i).tolist()} for i in world.object_indices],
                     "T_world_camera": np.asarray(obs["T_world_camera"]).tolist()}
            states.append(state)
            observation = Observation.from_gym(obs, info.get("privileged"))
            for name, policy in policies.items():
                policy.reset(info["policy_seed"])
                grasps = policy.plan(observation)
                kept = _feasible_grasps(grasps, observation.T_world_camera, env._executor, world, per_policy,
                                        per_object)
                for rank, target in kept:
                    trials.append({"trial": len(trials), "state": state["state"], "policy": name, "rank": rank,
                                   "target": target, "grasp": grasps.array[rank].tolist()})
            print(f"scene {scene} seed {seed}: {len(trials)} grasps so far", file=sys.stderr, flush=True)
    env.close()
    OUT.mkdir(parents=True, exist_ok=True)
    TRIALS.write_text(json.dumps({"format": "grasp-bench-backend-parity/1", "seeds": seeds,
                                  "per_policy": per_policy, "per_object": per_object,
                                  "states": states, "trials": trials}) + "\n", encoding="utf-8")
    print(f"{len(trials)} grasps on {len(states)} states -> {TRIALS}", file=sys.stderr)


# -- run -------------------------------------------------------------------------------------------
def attempt_world(state: dict, backend: str, mode: str, description, kinematics, overrides: dict | None = None):
    """A fresh world of ``backend`` holding a stored state, with the robot of ``mode`` and its executor:
    (world, executor); ``overrides`` maps "physics" / "executor" to fields of PhysicsConfig / ExecutorConfig
    (a VARIANTS entry). The caller closes the world."""
    from dataclasses import replace

    from grasp_bench.config import BenchConfig, resolve
    from grasp_bench.robot.executor import GraspExecutor
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.sim.backend import make_robot, make_world

    config = resolve(BenchConfig(), backend=backend, executor_mode=mode)
    object_set = load_object_set("delicate")
    overrides = overrides or {}
    world = make_world(replace(config.physics, **overrides.get("physics", {})))
    for obj in state["objects"]:
        world.add_object(obj["index"], object_set.get(obj["name"]), np.asarray(obj["T_world_object"]))
    robot = make_robot(world, description, mode)
    executor_config = replace(config.executor, **overrides.get("executor", {}))
    return world, GraspExecutor(world, robot, executor_config, kinematics if mode == "arm" else None)


def execute(trial: dict, state: dict, backend: str, mode: str, description=None, kinematics=None,
            overrides: dict | None = None) -> dict:
    """One scripted grasp in a fresh world of ``backend`` (``overrides``: see attempt_world): the outcome
    row (JSON-able)."""
    from grasp_bench.grasp import GraspSet
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.robot.kinematics import FR3Kinematics

    description = description or load_fr3()
    if mode == "arm" and kinematics is None:
        kinematics = FR3Kinematics(description)
    world, executor = attempt_world(state, backend, mode, description, kinematics, overrides)
    try:
        t0 = time.perf_counter()
        result = executor.execute(GraspSet(np.asarray([trial["grasp"]])), np.asarray(state["T_world_camera"]), seed=0)
        seconds = time.perf_counter() - t0
        # Where the object the grasp was aimed at ended up, for reading the disagreements.
        target = trial["target"]
        moved = None
        if target in world.object_indices:
            before = next(np.asarray(o["T_world_object"]) for o in state["objects"] if o["index"] == target)
            moved = round(float(np.linalg.norm(world.object_pose(target)[:3, 3] - before[:3, 3])), 5)
    finally:
        world.close()
    row = result.to_dict()
    return {"trial": trial["trial"], "backend": backend, "mode": mode, "outcome": row["outcome"],
            "object_name": row["object_name"], "detail": row["detail"], "failed_phase": row.get("failed_phase"),
            "physics": row.get("physics"), "target_displacement_m": moved, "seconds": round(seconds, 4)}


VARIANTS = {
    "pybullet-inertia": {"backend": "sapien", "help": "SAPIEN with PyBullet's effective object inertias"},
    "urdf-inertia": {"backend": "pybullet", "physics": {"pybullet_object_inertia": "urdf"},
                     "help": "PyBullet with the URDF's object inertias"},
    "close-0.35s": {"executor": {"close_time_s": 0.35}, "help": "the fingers given 0.35 s to close, not 0.6 s"},
    "hold-0.3s": {"executor": {"hold_time_s": 0.3}, "help": "a 0.3 s hold after the lift, not 0.5 s"},
    "solver-100": {"physics": {"solver_iterations": 100}, "help": "100 solver iterations per step, not 150"},
    "solver-75": {"physics": {"solver_iterations": 75}, "help": "75 solver iterations per step, not 150"},
    "rerun": {"help": "the default settings again, to time them beside the other variants"},
}
"""Named changes of one cell's physics or executor settings; their rows go under variants/, and ``report``
sets each against the default rows of the same backend and mode (and the other engine's)."""


def variant_path(backend: str, mode: str, variant: str) -> Path:
    """Where ``run --variant`` writes one cell's rows."""
    return OUT / "variants" / f"outcomes-{backend}-{mode}-{variant.replace('-', '_')}.jsonl"


def use_pybullet_inertia() -> None:
    """Give the SAPIEN backend's objects the inertias the PyBullet backend ends up with (its
    ``changeDynamics(mass=...)`` replaces the URDF's with a box estimate of the hull's bounds), to measure
    what that difference moves (``run --variant pybullet-inertia``)."""
    import grasp_bench.sim.sapien_world as sapien_world
    from grasp_bench.scene.object_set import load_object_set
    from grasp_bench.sim.pybullet_world import PyBulletWorld, pose_to_matrix

    world, tensors = PyBulletWorld(), {}
    for i, spec in enumerate(load_object_set("delicate").objects):
        T = np.eye(4)
        T[:3, 3] = (0.0, 0.3 * i, 1.0)
        world.add_object(i, spec, T)
        info = world.client.getDynamicsInfo(world.object_body(i), -1)
        R = pose_to_matrix(info[3], info[4])[:3, :3]
        tensors[str(spec.urdf)] = (float(info[0]), R @ np.diag(info[2]) @ R.T)
    world.close()
    urdf_inertia = sapien_world.urdf_inertia

    def pybullet_inertia(path):
        mass, _, T = urdf_inertia(path)
        return (mass, tensors[str(path)][1], T)

    sapien_world.urdf_inertia = pybullet_inertia


def run(backend: str, mode: str, limit: int | None, variant: str | None = None) -> None:
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.robot.kinematics import FR3Kinematics

    data = json.loads(TRIALS.read_text(encoding="utf-8"))
    states = {s["state"]: s for s in data["states"]}
    path = OUT / f"outcomes-{backend}-{mode}.jsonl"
    overrides = None
    if variant is not None:
        spec = VARIANTS[variant]
        if spec.get("backend", backend) != backend:
            raise SystemExit(f"--variant {variant} changes the {spec['backend']} backend only")
        if variant == "pybullet-inertia":
            use_pybullet_inertia()
        overrides = {k: spec[k] for k in ("physics", "executor") if k in spec}
        path = variant_path(backend, mode, variant)
        path.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if path.exists():
        done = {json.loads(line)["trial"] for line in path.read_text(encoding="utf-8").splitlines() if line.strip()}
    description = load_fr3()
    kinematics = FR3Kinematics(description) if mode == "arm" else None
    todo = [t for t in data["trials"] if t["trial"] not in done][:limit]
    with path.open("a", encoding="utf-8") as f:
        for k, trial in enumerate(todo):
            row = execute(trial, states[trial["state"]], backend, mode, description, kinematics, overrides)
            f.write(json.dumps(row, sort_keys=True) + "\n")
            f.flush()
            if k % 20 == 0:
                print(f"{backend} {mode}: {len(done) + k + 1}/{len(data['trials'])}", file=sys.stderr, flush=True)


# -- physical tests --------------------------------------------------------------------------------
WIDTH_OBJECTS = ("pen", "lip_balm", "die", "bottle_cap", "eraser", "aa_battery", "glue_stick")


def _lone_object(spec, backend: str, description):
    """A fresh world of ``backend`` with ``spec`` settled alone at (0.5, 0) and a floating hand with its
    executor: (world, executor). The caller closes the world."""
    from grasp_bench.robot.executor import ExecutorConfig, GraspExecutor
    from grasp_bench.sim.backend import make_robot, make_world
    from grasp_bench.sim.config import PhysicsConfig

    world = make_world(PhysicsConfig(backend=backend))
    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, 0.5 * spec.dimensions_m[2] + 0.002)
    world.add_object(0, spec, T)
    world.settle()
    return world, GraspExecutor(world, make_robot(world, description, "floating"), ExecutorConfig(mode="floating"))


def widths() -> dict:
    """A centred top-down grasp on each object alone on the table, both engines, floating hand: the
    outcome and the opening the pads stop at, beside the object's width plus the two 1 mm hull margins
    both engines give it. Which engine lets the pads sink into the object shows here."""
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.scene.object_set import load_object_set

    sys.path.insert(0, str(ROOT / "tests"))
    from helpers import top_down_grasp_world

    object_set, description = load_object_set("delicate"), load_fr3()
    out = {}
    for name in WIDTH_OBJECTS:
        spec = object_set.get(name)
        # The grasp closes across the shorter horizontal body axis (tests/helpers.top_down_grasp_world).
        row = {"mass_kg": spec.mass_kg, "contact_width_m": round(min(spec.dimensions_m[:2]) + 0.002, 6)}
        for backend in BACKENDS:
            world, executor = _lone_object(spec, backend, description)
            try:
                T = world.object_pose(0)
                grasp = top_down_grasp_world(T, spec.dimensions_m, spec.graspable_width_m,
                                             T[2, 3] + 0.5 * spec.dimensions_m[2], depth_m=0.02)
                result = executor.execute(grasp, np.eye(4))
                row[backend] = {"outcome": result.outcome.value,
                                "finger_width_after_close_m": result.record["physics"].get("finger_width_after_close_m")}
            finally:
                world.close()
        out[name] = row
        print(name, row, file=sys.stderr, flush=True)
    (OUT / "finger_widths.json").write_text(json.dumps(out, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return out


def pregrasp_check() -> dict:
    """The executor's pre-grasp test on both engines with the hand placed into an object (a closed pad 5 mm
    into the earbud case's lid): does ``update_contacts`` + the executor's pre-grasp test
    (``_robot_touches_scene``) see it?"""
    from grasp_bench.robot.description import load_fr3
    from grasp_bench.scene.object_set import load_object_set

    spec, description = load_object_set("delicate").get("earbud_case"), load_fr3()
    out = {}
    for backend in BACKENDS:
        world, executor = _lone_object(spec, backend, description)
        robot = executor.robot
        try:
            T_tcp = np.eye(4)
            T_tcp[:3, :3] = np.diag([1.0, -1.0, -1.0])
            T_tcp[:3, 3] = (0.5, 0.0, world.object_aabb(0)[1][2] + 0.0045)  # pad tips 9.5 mm below the TCP
            robot.teleport_tcp(T_tcp)
            robot.reset_fingers(0.01)
            world.update_contacts()
            forces = [f for _, f in robot.contacts_with_object(0)]
            out[backend] = {"contact_points": len(forces), "max_normal_force_n": round(max(forces, default=0.0), 3),
                            "pregrasp_collision": bool(executor._robot_touches_scene())}
        finally:
            world.close()
    (OUT / "pregrasp_check.json").write_text(json.dumps(out, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(json.dumps(out), file=sys.stderr)
    return out


# -- report ----------------------------------------------------------------------------------------
def _rows(backend: str, mode: str) -> dict[int, dict]:
    path = OUT / f"outcomes-{backend}-{mode}.jsonl"
    return {r["trial"]: r for r in map(json.loads, path.read_text(encoding="utf-8").splitlines())}


def report() -> None:
    data = json.loads(TRIALS.read_text(encoding="utf-8"))
    trials = {t["trial"]: t for t in data["trials"]}
    states = {s["state"]: s for s in data["states"]}
    summary = {"trials": len(trials), "states": len(states), "modes": {}}
    lines = []
    for mode in MODES:
        if not all((OUT / f"outcomes-{backend}-{mode}.jsonl").exists() for backend in BACKENDS):
            continue
        a, b = _rows("pybullet", mode), _rows("sapien", mode)
        paired = sorted(set(a) & set(b))
        agree = sum((a[t]["outcome"] == "success") == (b[t]["outcome"] == "success") for t in paired)
        same = sum(a[t]["outcome"] == b[t]["outcome"] for t in paired)
        confusion = Counter((a[t]["outcome"], b[t]["outcome"]) for t in paired)
        outcomes = sorted({o for pair in confusion for o in pair})
        disagreements = [t for t in paired if (a[t]["outcome"] == "success") != (b[t]["outcome"] == "success")]
        by_object = Counter()
        for t in disagreements:
            state = states[trials[t]["state"]]
            target = trials[t]["target"]
            name = next((o["name"] for o in state["objects"] if o["index"] == target), "?")
            by_object[(name, a[t]["outcome"], b[t]["outcome"])] += 1
        per_policy = {}
        for policy in POLICIES:
            ts = [t for t in paired if trials[t]["policy"] == policy]
            per_policy[policy] = {
                "n": len(ts),
                "agreement": sum((a[t]["outcome"] == "success") == (b[t]["outcome"] == "success") for t in ts) / max(1, len(ts)),
                "success_pybullet": sum(a[t]["outcome"] == "success" for t in ts),
                "success_sapien": sum(b[t]["outcome"] == "success" for t in ts)}
        summary["modes"][mode] = {
            "paired": len(paired), "success_agreement": agree / max(1, len(paired)),
            "outcome_agreement": same / max(1, len(paired)),
            "success_pybullet": sum(a[t]["outcome"] == "success" for t in paired),
            "success_sapien": sum(b[t]["outcome"] == "success" for t in paired),
            "per_policy": per_policy,
            "confusion": {f"{x} | {y}": n for (x, y), n in sorted(confusion.items())},
            "disagreements_by_object": {f"{n} | {x} | {y}": c for (n, x, y), c in by_object.most_common()},
            "disagreeing_trials": disagreements,
            "median_seconds": {"pybullet": float(np.median([a[t]["seconds"] for t in paired])),
                               "sapien": float(np.median([b[t]["seconds"] for t in paired]))},
        }
        m = summary["modes"][mode]
        lines += [f"### `{mode}` mode: {len(paired)} grasps", "",
                  f"Success agreement **{100 * m['success_agreement']:.1f} %** ({agree}/{len(paired)}); "
                  f"same outcome {100 * m['outcome_agreement']:.1f} % ({same}/{len(paired)}). Successes: "
                  f"PyBullet {m['success_pybullet']}, SAPIEN {m['success_sapien']}. By policy: "
                  + "; ".join(f"{p} {100 * v['agreement']:.1f} % of {v['n']} (successes {v['success_pybullet']} "
                              f"vs {v['success_sapien']})" for p, v in per_policy.items()) + ".", "",
                  "Rows PyBullet, columns SAPIEN:", "",
                  "| PyBullet \\ SAPIEN | " + " | ".join(outcomes) + " |", "|---|" + "---|" * len(outcomes)]
        for x in outcomes:
            lines.append(f"| {x} | " + " | ".join(str(confusion.get((x, y), "")) for y in outcomes) + " |")
        lines += ["", "Success disagreements by target object (PyBullet outcome / SAPIEN outcome):", ""]
        lines += [f"- {n}: {x} / {y}: {c}" for (n, x, y), c in by_object.most_common()] or ["- none"]
        lines.append("")
    for mode in MODES:
        path = OUT / "variants" / f"outcomes-sapien-{mode}-pybullet_inertia.jsonl"
        if path.exists() and mode in summary["modes"]:
            a, b = _rows("pybullet", mode), _rows("sapien", mode)
            v = {r["trial"]: r for r in map(json.loads, path.read_text(encoding="utf-8").splitlines())}
            ok = lambda rows, t: rows[t]["outcome"] == "success"  # noqa: E731
            paired = sorted(set(a) & set(v))
            summary["modes"][mode]["pybullet_inertia_variant"] = {
                "success_agreement_with_pybullet": sum(ok(a, t) == ok(v, t) for t in paired) / len(paired),
                "success_agreement_with_sapien": sum(ok(b, t) == ok(v, t) for t in paired) / len(paired)}
            lines += [f"SAPIEN with PyBullet's effective object inertias (`run --variant pybullet-inertia`), "
                      f"`{mode}`: agrees with PyBullet on {sum(ok(a, t) == ok(v, t) for t in paired)}/{len(paired)} "
                      f"grasps and with SAPIEN's own on {sum(ok(b, t) == ok(v, t) for t in paired)}/{len(paired)}.", ""]
    for variant, spec in VARIANTS.items():
        for backend in ("pybullet", "sapien"):
            for mode in MODES:
                path = variant_path(backend, mode, variant)
                if variant == "pybullet-inertia" or not path.exists() or mode not in summary["modes"]:
                    continue
                own, other = _rows(backend, mode), _rows("sapien" if backend == "pybullet" else "pybullet", mode)
                v = {r["trial"]: r for r in map(json.loads, path.read_text(encoding="utf-8").splitlines())}
                ok = lambda rows, t: rows[t]["outcome"] == "success"  # noqa: E731
                paired = sorted(set(own) & set(other) & set(v))
                with_own = sum(ok(own, t) == ok(v, t) for t in paired)
                with_other = sum(ok(other, t) == ok(v, t) for t in paired)
                summary["modes"][mode].setdefault("variants", {})[f"{backend} {variant}"] = {
                    "paired": len(paired), "successes": sum(ok(v, t) for t in paired),
                    "successes_default": sum(ok(own, t) for t in paired),
                    "success_agreement_with_default": with_own / len(paired),
                    "success_agreement_with_other_engine": with_other / len(paired),
                    "median_seconds": float(np.median([v[t]["seconds"] for t in paired]))}
                lines += [f"{backend} variant `{variant}` ({spec['help']}; `run --backend {backend} --mode {mode} "
                          f"--variant {variant}`), `{mode}`: {sum(ok(v, t) for t in paired)} successes against "
                          f"{sum(ok(own, t) for t in paired)} by default; same success verdict as the default on "
                          f"{with_own}/{len(paired)} grasps, as the other engine on {with_other}/{len(paired)} (the "
                          f"default: {sum(ok(own, t) == ok(other, t) for t in paired)}); median "
                          f"{np.median([v[t]['seconds'] for t in paired]):.3f} s per grasp (times compare only "
                          f"between variants run beside each other, such as `rerun`).", ""]
    for name, title in (("finger_widths.json", "Physical test: where the pads stop (`widths`)"),
                        ("pregrasp_check.json", "Physical test: a hand placed into an object (`pregrasp`)")):
        if (OUT / name).exists():
            lines += [f"### {title}", "", "```json", (OUT / name).read_text(encoding="utf-8").strip(), "```", ""]
    (OUT.parent / "backend_parity.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n",
                                                    encoding="utf-8")
    header = [
        "# Backend parity: PyBullet vs SAPIEN on the same scripted grasps", "",
        f"{len(trials)} grasps (oracle and antipodal, at most 5 per policy and 2 per object on each state) on "
        f"{len(states)} PyBullet-settled states (delicate scenes 0-4, seeds 0-{data['seeds'] - 1}), each executed "
        "alone from the stored state in a fresh world of each engine, in both executor modes. Regenerate with "
        "`python benchmarks/backend_parity.py make && ... run --backend B --mode M` (4 cells) `&& ... widths && "
        "... pregrasp && ... report`. What the disagreements are, and which engine is wrong where: "
        "[docs/backends.md](../docs/backends.md#parity-do-the-engines-agree).", ""]
    (OUT.parent / "backend_parity.md").write_text("\n".join(header + lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    m = sub.add_parser("make")
    m.add_argument("--seeds", type=int, default=6, help="evaluation seeds 0..N-1 of each of the 5 scenes")
    m.add_argument("--per-policy", type=int, default=5, help="grasps kept per policy and state")
    m.add_argument("--per-object", type=int, default=2, help="at most this many of them aimed at one object")
    r = sub.add_parser("run")
    r.add_argument("--backend", choices=BACKENDS, required=True)
    r.add_argument("--mode", choices=MODES, required=True)
    r.add_argument("--limit", type=int, default=None, help="run at most this many new trials")
    r.add_argument("--variant", choices=tuple(VARIANTS), default=None,
                   help="; ".join(f"{k}: {v['help']}" for k, v in VARIANTS.items()) + " (rows under variants/)")
    sub.add_parser("report")
    sub.add_parser("widths", help="the physical test: where the pads stop on lone objects, both engines")
    sub.add_parser("pregrasp", help="does the executor's pre-grasp test see a hand placed into an object?")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)  # IK on shared cores (tests/conftest.py)
    if args.command == "make":
        make(args.seeds, args.per_policy, args.per_object)
    elif args.command == "run":
        run(args.backend, args.mode, args.limit, args.variant)
    elif args.command == "widths":
        widths()
    elif args.command == "pregrasp":
        pregrasp_check()
    else:
        report()


if __name__ == "__main__":
    main()
