"""Checks of the indoor navigation case that docs/indoor-navigation.md quotes, each with real rollouts
(visreach.core.simulate.ClosedLoop: the variant's own sensor and policy at every 0.1 s step, RK4).

    python scripts/indoor_check.py reach  [--n 1000]            # the expert's reach from free states
    python scripts/indoor_check.py doomed [--set K=V ...]        # the doomed set on the spec's grid
    python scripts/indoor_check.py tube RUN [--n 200]            # tube vs rollouts, both variants
    python scripts/indoor_check.py field RUN [--variant ideal]   # tube vs rollouts of the field it was solved on
    python scripts/indoor_check.py resolve RUN --solver YAML ... # a run's stored field solved again, each tube checked
    python scripts/indoor_check.py compare RUN OTHER             # two runs on different x, y grids, verdicts compared
    python scripts/indoor_check.py hypotheses [--images DIR]     # the paper's three failure hypotheses
    python scripts/indoor_check.py summary RUN --doomed M.npy    # failures of each variant, vision's outside the doomed set
    python scripts/indoor_check.py rooms [--n 100]               # camera and expert reach, in train rooms and the held-out office
    python scripts/indoor_check.py crashes RUN [--n 200]         # what the camera loop hits from vision-induced states
    python scripts/indoor_check.py waypoints RUN --hypothesis recess  # do the network's waypoints point into walls?
    python scripts/indoor_check.py building --layout studio --goal 6 4.5 [--weights W] [--n 100]
                                                                 # camera and expert reach in another building

`tube` reads RUN/results.h5 of `visreach verify specs/waypoint-nav.yaml --out RUN`, picks seeded
random grid nodes that are free and more than one cell from the tube's boundary (every neighbour
within one cell has the same verdict), and rolls each variant out from them for the horizon.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

SPEC = Path(__file__).resolve().parents[1] / "specs" / "waypoint-nav.yaml"  # --spec picks another


def spec_layout(loaded):
    """The layout the spec's obstacle set is built from, and its goal (the policy's)."""
    from visreach.worlds.layout import load_layout

    cfg = loaded.base.spec.obstacles.config
    return load_layout(SPEC.parent / cfg["layout"]), tuple(loaded.base.spec.policy.config["goal"])


BOUNDS = {"a": (-1.0, 1.0), "alpha": (-2.0, 2.0)}  # the planner's acceleration clip (spec limits)


def free_starts(expert, n, rng, v=None, region=((6.0, 4.5), (16.0, 14.5))):
    """n seeded positions in the region, clear of the inflated obstacles, connected to the goal."""
    pts = []
    while len(pts) < n:
        xy = rng.uniform(region[0], region[1], size=(4 * n, 2))
        ok = np.isfinite(expert.cost(xy)) & (np.hypot(xy[:, 0] - expert.goal[0], xy[:, 1] - expert.goal[1]) > 0.3)
        pts.extend(xy[ok].tolist())
    xy = np.array(pts[:n])
    th = rng.uniform(-np.pi, np.pi, n)
    if v is None:
        return np.column_stack([xy, th, rng.uniform(0, 0.6, n), rng.uniform(-1.1, 1.1, n)])
    return np.column_stack([xy, th, np.full(n, v), np.zeros(n)])


def reach(args):
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop

    loop = ClosedLoop(load_spec(SPEC, args.set).variants["ideal"])
    for label, v in (("v = 0.3, omega = 0", 0.3), ("all v, omega", None)):
        x0 = free_starts(loop.policy.expert, args.n, np.random.default_rng(args.seed), v)
        t = time.perf_counter()
        r = loop.rollout(x0, horizon=loop.variant.spec.analysis.horizon, dt=0.1, hold=True)
        crashed = np.isfinite(r.failure_time)
        print(f"expert, {label}: reached the goal from {(~r.failed).mean():.1%} of {args.n} free starts "
              f"(crashed {crashed.mean():.1%}, timed out {(r.failed & ~crashed).mean():.1%}; "
              f"{time.perf_counter() - t:.1f} s)")
    loop.close()


def doomed(args):
    from visreach.analysis.doomed import doomed_set
    from visreach.core.loader import load_spec
    from visreach.core.sets import ProblemSets

    variant = load_spec(SPEC, args.set).variants["ideal"]
    grid = variant.grid
    free = ProblemSets.on_grid(ProblemSets.of(variant).obstacle, grid) > 0
    t = time.perf_counter()
    d = doomed_set(variant, BOUNDS, saturate=("v", "omega"), avoid_only=args.avoid_only, horizon=args.horizon)
    kind = "cannot avoid the obstacles" if args.avoid_only else "cannot reach the goal"
    iv, io = grid.axes[3].nearest(0.3), grid.axes[4].nearest(0.0)
    print(f"doomed ({kind}, any |a| <= 1, |alpha| <= 2) on {'x'.join(map(str, grid.shape))}: "
          f"{d.mask[free].mean():.1%} of the free states, {d.mask[..., iv, io][free[..., iv, io]].mean():.1%} "
          f"at v = 0.3, omega = 0 ({time.perf_counter() - t:.0f} s, {d.info['steps']} steps)")
    if args.out:
        np.save(args.out, d.mask)


def checked_nodes(data, n, seed, balanced=False):
    """Seeded random grid nodes that are free and more than one cell from the tube's boundary (every
    neighbour within one cell has the same verdict and is free): (index tuple, states [n, 5], eligible).
    `balanced`: half of them where the tube says fail, half where it says reach (as many as there are),
    so that a tube holding most of the floor is checked on its failures too."""
    from scipy import ndimage

    grid, fail, free = data.grid, data.tube, data.obstacle > 0
    modes = ["wrap" if a.periodic else "nearest" for a in grid.axes]
    same = ndimage.maximum_filter(fail, size=3, mode=modes) == ndimage.minimum_filter(fail, size=3, mode=modes)
    eligible = np.flatnonzero((same & ndimage.minimum_filter(free, size=3, mode=modes)).reshape(-1))
    rng = np.random.default_rng(seed)
    if balanced:
        says = fail.reshape(-1)[eligible]
        halves = [eligible[says], eligible[~says]]
        k = min(n // 2, len(halves[0]))
        pick = np.concatenate([rng.choice(halves[0], size=k, replace=False),
                               rng.choice(halves[1], size=min(n - k, len(halves[1])), replace=False)])
    else:
        pick = rng.choice(eligible, size=min(n, len(eligible)), replace=False)
    idx = np.unravel_index(pick, grid.shape)
    return idx, np.stack([grid.coordinates[d][i] for d, i in enumerate(idx)], axis=1), eligible


def field_rollouts(data, field, x0, dt=0.02):
    """RK4 on the sampled closed-loop field, multilinearly interpolated (what the solver is given),
    with the solver's own goal and obstacle level functions interpolated from the grid; True = failed."""
    grid = data.grid
    x, done, reached = x0.copy(), np.zeros(len(x0), bool), np.zeros(len(x0), bool)
    done |= grid.interpolate(data.obstacle, x) <= 0
    for _ in range(int(round(data.horizon / dt))):
        k1 = grid.interpolate(field, x)
        k2 = grid.interpolate(field, x + 0.5 * dt * k1)
        k3 = grid.interpolate(field, x + 0.5 * dt * k2)
        k4 = grid.interpolate(field, x + dt * k3)
        x = np.where(done[:, None], x, x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
        done |= grid.interpolate(data.obstacle, x) <= 0
        hit = (grid.interpolate(data.target, x) <= 0) & ~done
        reached |= hit
        done |= hit
    return ~reached


def field(args):
    """Which of the tube's errors the solver makes: real rollouts against rollouts of the field it was given."""
    import h5py

    from visreach.analysis.data import from_h5
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop

    loaded = load_spec(SPEC, args.set)
    for name, data in from_h5(Path(args.run), loaded).items():
        if args.variant and name not in args.variant:
            continue
        with h5py.File(Path(args.run) / "results.h5") as fh:
            f = fh[f"{name}/field"][...].astype(np.float64)
        idx, x0, _ = checked_nodes(data, args.n, args.seed)
        loop = ClosedLoop(data.variant)
        real = loop.rollout(x0, horizon=data.horizon, dt=0.1, hold=True).failed
        loop.close()
        t = time.perf_counter()
        interp = field_rollouts(data, f, x0)
        says = data.tube[idx]
        wrong = says & ~real
        print(f"{name}: tube says fail on {says.sum()} of {len(x0)} nodes, real rollouts reach the goal from {wrong.sum()} "
              f"of them; the interpolated field reaches it from {(wrong & ~interp).sum()} of those (the solver's "
              f"error) and fails from {(wrong & interp).sum()} (the field's); field vs real {(interp == real).mean():.1%}, "
              f"field vs tube {(interp == says).mean():.1%} ({time.perf_counter() - t:.0f} s)")


def resolve(args):
    """The stored field of one variant solved again with each --solver ({type, config} as YAML), and
    each tube checked against real rollouts from its own 200 seeded nodes, as `tube` does."""
    import h5py
    import yaml

    from visreach.analysis.data import from_h5
    from visreach.core.loader import load_spec
    from visreach.core.problem import Problem
    from visreach.core.simulate import ClosedLoop

    loaded = load_spec(SPEC, args.set)
    data = from_h5(Path(args.run), loaded)[args.variant]
    with h5py.File(Path(args.run) / "results.h5") as fh:
        f = fh[f"{args.variant}/field"][...]
    free = data.obstacle > 0
    loop = ClosedLoop(data.variant)
    for text in args.solver:
        choice = yaml.safe_load(text)
        spec = load_spec(SPEC, args.set + [f"analysis.solver={text}"]).variants[args.variant]
        solver = spec.solver.create(spec.system)
        t = time.perf_counter()
        sol = solver.solve(Problem(grid=data.grid, field=f, mode="brat", target=data.target, horizon=data.horizon,
                                   obstacle=data.obstacle))
        wall = time.perf_counter() - t
        solver.close()
        fail = sol.failing("brat")
        checked = dataclasses.replace(data, tube=fail)
        idx, x0, eligible = checked_nodes(checked, args.n, args.seed)
        r = loop.rollout(x0, horizon=data.horizon, dt=0.1, hold=True)
        says = fail[idx]
        print(f"{choice}: solve {wall:.1f} s ({sol.steps} steps); tube {1 - fail[free].mean():.1%} of free states; "
              f"{(says == r.failed).mean():.1%} agreement on {len(x0)} nodes ({len(eligible):,} eligible); in the tube "
              f"{(~says).sum()}: {(~r.failed[~says]).sum()} reached the goal; outside {says.sum()}: {r.failed[says].sum()} "
              "failed", flush=True)
    loop.close()


def tube(args):
    from visreach.analysis.data import from_h5
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop

    loaded = load_spec(SPEC, args.set)
    datas = from_h5(Path(args.run), loaded)
    doomed = np.load(args.doomed) if args.doomed else None
    out = {}
    for name, data in datas.items():
        if args.variant and name not in args.variant:
            continue
        grid, fail = data.grid, data.tube
        free = data.obstacle > 0
        idx, x0, eligible = checked_nodes(data, args.n, args.seed, balanced=args.balanced)
        pick = x0
        loop = ClosedLoop(data.variant)
        t = time.perf_counter()
        r = loop.rollout(x0, horizon=data.horizon, dt=0.1, hold=True)
        loop.close()
        tube_says_fail = fail[idx]
        agree = tube_says_fail == r.failed
        inside = ~tube_says_fail
        line = (f"{name}: {agree.mean():.1%} agreement on {len(pick)} nodes ({len(eligible):,} eligible); "
                f"in the tube {inside.sum()}: {(~r.failed[inside]).sum()} reached the goal; "
                f"outside {(~inside).sum()}: {r.failed[~inside].sum()} failed "
                f"({time.perf_counter() - t:.0f} s); tube {1 - fail[free].mean():.1%} of free states")
        if doomed is not None:
            line += f"; doomed among the outside starts that reached the goal: {doomed[idx][~inside & ~r.failed].sum()}"
        print(line)
        out[name] = {"agreement": float(agree.mean()), "n": int(len(pick)), "in_tube": int(inside.sum()),
                     "in_tube_reached": int((~r.failed[inside]).sum()), "outside": int((~inside).sum()),
                     "outside_failed": int(r.failed[~inside].sum()), "tube_of_free": float(1 - fail[free].mean())}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


# The paper's hypotheses: a start that should show each, and the ablation that tests its cause.
HYPOTHESES = {
    # the closed glass door at x = 9 in the partition y = 7.6: the floor behind it is seen through it
    "glass-door": ((9.0, 6.85, 1.5707963267948966, 0.3, 0.0), ["sensor.config.show_glass=true"]),
    # the recess by the shelf and cabinet against the dark east wall, facing it 0.6 m out (the docs
    # quote a first try from (15.1, 9.45), 0.22 m out, where every policy crashed, the expert too)
    "recess": ((14.6, 9.3, 0.0, 0.3, 0.0), ["sensor.config.materials.accent=[0.80, 0.78, 0.72]"]),
    # from the recess start the camera run hits the chair south of the square table: is it the chair's look?
    "chair-on-the-way": ((14.6, 9.3, 0.0, 0.3, 0.0), ["sensor.config.materials.chair_red=[0.9, 0.9, 0.1]"]),
    # past the chair by the square table (a chair's legs with floor between them), towards the goal
    "thin-obstacles": ((11.3, 12.3, -1.5707963267948966, 0.3, 0.0), ["sensor.config.materials.chair_red=[0.9, 0.9, 0.1]"]),
}


def hypotheses(args):
    from visreach.analysis.trajectories import to_rgb
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop

    images = Path(args.images) if args.images else None
    if images:
        images.mkdir(parents=True, exist_ok=True)
    datas = None
    if args.run:
        from visreach.analysis.data import from_h5

        datas = from_h5(Path(args.run))
    for name, (x0, ablation) in HYPOTHESES.items():
        if args.only and name not in args.only:
            continue
        row = [name, f"start {x0}"]
        if datas is not None:
            row.append(_what_the_tubes_say(datas, x0))
        for label, overrides, variant in (("camera", [], "base"), ("ablated camera", ablation, "base"),
                                          ("expert", [], "ideal")):
            loaded = load_spec(SPEC, args.set + overrides)
            loop = ClosedLoop(loaded.base if variant == "base" else loaded.variants[variant])
            r = loop.rollout(np.array([x0]), horizon=loaded.base.spec.analysis.horizon, dt=0.1, hold=True,
                             keep_observations=images is not None and variant == "base")
            loop.close()
            end = r.states[-1, 0]
            crashed = np.isfinite(r.failure_time[0])
            outcome = "reached the goal" if not r.failed[0] else (
                f"crashed at t = {r.failure_time[0]:.1f} s, ({end[0]:.2f}, {end[1]:.2f})" if crashed else "timed out")
            row.append(f"{label}: {outcome}")
            if images is not None and r.observations:
                from PIL import Image

                k = int(round(r.failure_time[0] / 0.1)) - 1 if crashed else len(r.observations) - 1
                for tag, obs in (("start", r.observations[0]), ("end", r.observations[max(0, min(k, len(r.observations) - 1))])):
                    Image.fromarray(to_rgb(obs[0])).resize((192, 192), Image.NEAREST).save(
                        images / f"{name}-{label.replace(' ', '-')}-{tag}.png")
        print("; ".join(row))


def _what_the_tubes_say(datas, x0):
    """The two tubes at the node nearest x0, and the vision-induced share of the free cells within 0.5 m
    of it (every heading, v and omega): does the report see a failure there?"""
    cam, ideal = datas["nominal"], datas["ideal"]
    grid = cam.grid
    i = grid.nearest_index(dict(zip(grid.names, x0)))
    verdict = lambda d: "fails" if d.tube[i] else "reaches"  # noqa: E731
    X, Y = np.meshgrid(grid.coordinates[0], grid.coordinates[1], indexing="ij")
    near = np.hypot(X - x0[0], Y - x0[1]) <= 0.5
    free = cam.obstacle > 0
    vision = cam.tube & ~ideal.tube & free
    share = vision[near].sum() / max(1, free[near].sum())
    return (f"tubes at the nearest node: camera {verdict(cam)}, expert {verdict(ideal)}"
            f" (vision-induced there: {'yes' if vision[i] else 'no'}); within 0.5 m {share:.0%} of the free cells vision-induced")


# a goal per room: the spec's in the held-out office, and goals of the network's training set in two
# train rooms (specs/models/waypoint_nav.json, train_goals)
ROOM_GOALS = {"office": (11.0, 9.5), "kitchen": (13.798793891364863, 3.902755657606898),
              "open-office": (5.824705604168251, 3.692310668887523)}


def rooms(args):
    """The camera's and the expert's closed loops towards a goal in each room, from seeded free starts in
    that room (v = 0.3, omega = 0, any heading): does the network drive where it has seen the rooms?"""
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop

    for room, (gx, gy) in ROOM_GOALS.items():
        if args.room and room not in args.room:
            continue
        goal = [f"goal=(x - {gx})**2 + (y - {gy})**2 <= 0.3**2", f"policy.config.goal=[{gx}, {gy}]",
                f"variants.ideal.policy.config.goal=[{gx}, {gy}]",
                # the whole floor, so that the spec's check finds the goal on the grid (rollouts use no grid)
                "system.states.x.range=[0.0, 16.0]", "system.states.y.range=[0.0, 14.0]"]
        loaded = load_spec(SPEC, args.set + goal)
        loops = {"camera": ClosedLoop(loaded.base), "expert": ClosedLoop(loaded.variants["ideal"])}
        expert = loops["expert"].policy.expert
        rect = next(r.rect for r in expert.layout.spec.rooms if r.name == room)
        rng = np.random.default_rng(args.seed)
        pts = []
        while len(pts) < args.n:
            xy = rng.uniform(rect[:2], rect[2:], size=(4 * args.n, 2))
            ok = np.isfinite(expert.cost(xy)) & (np.hypot(xy[:, 0] - gx, xy[:, 1] - gy) > 0.3)
            pts.extend(xy[ok].tolist())
        xy = np.array(pts[:args.n])
        x0 = np.column_stack([xy, rng.uniform(-np.pi, np.pi, args.n), np.full(args.n, 0.3), np.zeros(args.n)])
        row = [f"{room} (goal ({gx:.2f}, {gy:.2f}), {args.n} free starts in the room)"]
        for label, loop in loops.items():
            t = time.perf_counter()
            r = loop.rollout(x0, horizon=loaded.base.spec.analysis.horizon, dt=0.1, hold=True)
            crashed = np.isfinite(r.failure_time)
            row.append(f"{label} reached {(~r.failed).mean():.0%}, crashed {crashed.mean():.0%} "
                       f"({time.perf_counter() - t:.0f} s)")
            loop.close()
        print("; ".join(row), flush=True)


def building(args):
    """The camera's and the expert's closed loops in another building (specs/layouts/NAME.yaml) towards
    --goal, from seeded free starts anywhere on its floor connected to the goal, at v = 0.3, omega = 0 (any
    heading), with --weights: the held-out rate of a network trained on the other buildings."""
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop
    from visreach.worlds.layout import load_layout

    rel = f"layouts/{args.layout}.yaml"
    layout = load_layout(SPEC.parent / rel)
    (gx, gy), (x0, y0, x1, y1) = args.goal, layout.bounds
    over = [f"goal=(x - {gx})**2 + (y - {gy})**2 <= 0.3**2", f"policy.config.goal=[{gx}, {gy}]",
            f"variants.ideal.policy.config.goal=[{gx}, {gy}]", f"sensor.config.layout={rel}",
            f"obstacles.config.layout={rel}", f"variants.ideal.policy.config.layout={rel}",
            f"system.states.x.range=[{x0}, {x1}]", f"system.states.y.range=[{y0}, {y1}]",
            "report.hypotheses=[]"]  # their boxes lie in the office, outside another building's range
    if args.weights:
        over.append(f"policy.config.weights={args.weights}")
    loaded = load_spec(SPEC, args.set + over)
    loops = {"camera": ClosedLoop(loaded.base), "expert": ClosedLoop(loaded.variants["ideal"])}
    start = free_starts(loops["expert"].policy.expert, args.n, np.random.default_rng(args.seed), 0.3,
                        region=((x0, y0), (x1, y1)))
    row = [f"{args.layout} (goal ({gx:g}, {gy:g}), {args.n} seeded free starts connected to it, v = 0.3, omega = 0)"]
    out = {}
    for label, loop in loops.items():
        t = time.perf_counter()
        # live_only: the same outcomes as hold=True, without rendering the rollouts that have ended
        r = loop.rollout(start, horizon=loaded.base.spec.analysis.horizon, dt=0.1, hold=True, live_only=True)
        crashed = np.isfinite(r.failure_time)
        out[label] = {"reached": float((~r.failed).mean()), "crashed": float(crashed.mean()), "n": int(args.n)}
        row.append(f"{label} reached {(~r.failed).mean():.1%}, crashed {crashed.mean():.1%} "
                   f"({time.perf_counter() - t:.0f} s)")
        # by the room the start lies in: which parts of the building the loop gets out of
        room = layout.room_of(start[:, :2])
        names = [layout.spec.rooms[i].name if i >= 0 else "none" for i in room]
        by_room = {n: (int((~r.failed)[np.array(names) == n].sum()), names.count(n)) for n in dict.fromkeys(names)}
        out[label]["by_room"] = {n: {"reached": a, "starts": b} for n, (a, b) in by_room.items()}
        row.append(f"{label} by start room: " + ", ".join(f"{n} {a} of {b}" for n, (a, b) in by_room.items()))
        if label == "camera":
            hit = layout.nearest_part(r.states[-1][crashed][:, :2])
            from collections import Counter

            kinds = Counter(h.split(" at ")[0] for h in hit)
            row.append("camera crashes at " + ", ".join(f"{k} {v}" for k, v in kinds.most_common(6)))
        loop.close()
    print("; ".join(row), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


def crashes(args):
    """Seeded vision-induced nodes (the camera's tube fails, the expert's reaches; more than one cell
    inside that set), rolled out with the camera and the expert; the camera's crashes grouped by the
    obstacle they hit. Which obstacles does vision cost, and from where?"""
    from collections import Counter

    from scipy import ndimage

    from visreach.analysis.data import from_h5
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop

    loaded = load_spec(SPEC, args.set)
    datas = from_h5(Path(args.run), loaded)
    cam, ideal = datas["nominal"], datas["ideal"]
    grid = cam.grid
    vision = cam.tube & ~ideal.tube & (cam.obstacle > 0)
    modes = ["wrap" if a.periodic else "nearest" for a in grid.axes]
    deep = ndimage.minimum_filter(vision, size=3, mode=modes)
    eligible = np.flatnonzero(deep.reshape(-1))
    pick = np.random.default_rng(args.seed).choice(eligible, size=min(args.n, len(eligible)), replace=False)
    idx = np.unravel_index(pick, grid.shape)
    x0 = np.stack([grid.coordinates[d][i] for d, i in enumerate(idx)], axis=1)
    from types import SimpleNamespace

    layout, _ = spec_layout(loaded)
    if args.reuse:  # the rollouts of an earlier `crashes --out` from the same nodes
        saved = np.load(args.reuse)
        if saved["starts"].shape != x0.shape or not np.allclose(saved["starts"], x0):
            raise SystemExit(f"{args.reuse} holds other starts (another run, --n or --seed)")
        end = saved["camera_end"]
        r = SimpleNamespace(failed=saved["camera_failed"], failure_time=saved["camera_crash_time"],
                            states=end[None])
        e = SimpleNamespace(failed=saved["expert_failed"])
    else:
        results = {}
        for name, variant in (("camera", loaded.base), ("expert", loaded.variants["ideal"])):
            loop = ClosedLoop(variant)
            results[name] = loop.rollout(x0, horizon=cam.horizon, dt=0.1, hold=True)
            loop.close()
        r, e = results["camera"], results["expert"]
    crashed = np.isfinite(r.failure_time)
    print(f"{len(x0)} vision-induced nodes ({len(eligible):,} more than a cell inside the set of {vision.sum():,}): "
          f"camera reached the goal from {(~r.failed).sum()}, crashed from {crashed.sum()}, timed out from "
          f"{(r.failed & ~crashed).sum()}; the expert reached it from {(~e.failed).sum()}")
    ends = r.states[-1][crashed]
    hit = layout.nearest_part(ends[:, :2])
    starts = x0[crashed]
    print("what the camera loop hit (nearest footprint at the crash):")
    for part, n in Counter(hit).most_common():
        rows = [i for i, h in enumerate(hit) if h == part]
        t = r.failure_time[crashed][rows]
        ex = starts[rows[0]]
        at = ends[rows, :2]
        print(f"  {part:28s}: {n:3d} crashes ({n / crashed.sum():4.0%}), after {np.median(t):4.1f} s "
              f"(median), crash points x {at[:, 0].min():.2f}-{at[:, 0].max():.2f} (median {np.median(at[:, 0]):.2f}), "
              f"y {at[:, 1].min():.2f}-{at[:, 1].max():.2f}; e.g. from ({ex[0]:.2f}, {ex[1]:.2f}, {ex[2]:.2f}, {ex[3]:.2f}, {ex[4]:.2f})")
    if args.out:
        np.savez(args.out, starts=x0, camera_failed=r.failed, camera_crash_time=r.failure_time,
                 camera_end=r.states[-1], expert_failed=e.failed)
    if args.ablate:
        # the counterfactual: the same crashed starts with the scene changed; a group whose crashes
        # the change prevents is caused by what it changed
        loop = ClosedLoop(load_spec(SPEC, args.set + args.ablate).base)
        a = loop.rollout(starts, horizon=cam.horizon, dt=0.1, hold=True)
        loop.close()
        a_hit = layout.nearest_part(a.states[-1][:, :2])
        a_crashed = np.isfinite(a.failure_time)
        print(f"with {' '.join(args.ablate)}: of the {len(starts)} crashed starts {(~a.failed).sum()} reach the goal")
        for part, n in Counter(hit).most_common():
            rows = [i for i, h in enumerate(hit) if h == part]
            same = sum(1 for i in rows if a_crashed[i] and a_hit[i] == part)
            other = Counter(a_hit[i] for i in rows if a_crashed[i] and a_hit[i] != part)
            timed_out = int((a.failed[rows] & ~a_crashed[rows]).sum())
            print(f"  {part:28s}: {n:3d} crashes -> {int((~a.failed[rows]).sum()):3d} reach the goal, "
                  f"{same:3d} crash there again, {sum(other.values()):3d} crash elsewhere"
                  f"{' (' + ', '.join(f'{k}: {v}' for k, v in other.most_common(3)) + ')' if other else ''}, {timed_out} time out")


def waypoints(args):
    """Where the network's waypoints point, along the camera loop's rollouts from a hypothesis's
    vision-induced states (RUN/hypotheses/NAME.json): the share of frames before the crash whose waypoint
    (world frame) lies inside an obstacle, or within the robot's radius of one, against the expert's
    waypoints at the same states. The paper's recess finding names a waypoint into the wall as the cause."""
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop
    from visreach.plugins.policies.waypoint_nav.expert import Expert

    loaded = load_spec(SPEC, args.set)
    answer = json.loads((Path(args.run) / "hypotheses" / f"{args.hypothesis}.json").read_text())
    names = loaded.base.system.states
    x0 = np.array([[s["start"][n] for n in names] for s in answer["states"] if s["vision_induced"]])
    layout, goal = spec_layout(loaded)
    inflate = float(loaded.base.spec.obstacles.config.get("inflate", 0.18))
    expert = Expert(layout, goal, inflate=inflate)
    loop = ClosedLoop(loaded.base)
    ro = loop.rollout(x0, horizon=loaded.base.spec.analysis.horizon, dt=0.1, hold=True)
    frames = []
    for b in range(len(x0)):
        end = len(ro.times) if not np.isfinite(ro.failure_time[b]) else int(np.searchsorted(ro.times, ro.failure_time[b]))
        frames.append(ro.states[:max(end, 1), b])
    xs = np.concatenate(frames)
    wp = np.concatenate([loop.policy.waypoints(loop.policy.encode(loop.sensor.observe(xs[i:i + 256, :3])), xs[i:i + 256])
                         for i in range(0, len(xs), 256)])
    loop.close()
    c, s_ = np.cos(xs[:, 2]), np.sin(xs[:, 2])
    world = np.stack([xs[:, 0] + c * wp[:, 0] - s_ * wp[:, 1], xs[:, 1] + s_ * wp[:, 0] + c * wp[:, 1]], axis=1)
    ew, _, valid = expert.waypoints(xs[:, :3])
    print(f"{args.hypothesis}: {len(x0)} vision-induced states, {len(xs)} camera frames before the crash")
    for what, margin in (("inside an obstacle itself", 0.0), ("within the robot's radius of one", inflate)):
        inside = layout.signed_distance(world) < margin
        e_inside = layout.signed_distance(ew[:, :2]) < margin
        cuts = np.cumsum([len(f) for f in frames])[:-1]
        per_run, e_run = np.split(inside, cuts), np.split(np.where(valid, e_inside, np.nan), cuts)
        print(f"  waypoint {what}: the network's in {inside.mean():.1%} of the frames (the last 10 of each run "
              f"{np.mean([r[-10:].mean() for r in per_run]):.1%}; runs with any {sum(r.any() for r in per_run)} of "
              f"{len(per_run)}); the expert's at the same states in {e_inside[valid].mean():.1%} of the "
              f"{valid.sum()} it can plan from (the last 10 of each run {np.nanmean(np.concatenate([r[-10:] for r in e_run])):.1%})")


def compare(args):
    """Two runs of the spec on different grids (x, y at 51 against 76, v and omega at 6 against 11):
    their verdicts on the nodes both grids have, and each run's vision-induced share."""
    from visreach.analysis.data import from_h5

    a, b = from_h5(Path(args.run)), from_h5(Path(args.other))
    ga, gb = a["nominal"].grid, b["nominal"].grid

    def shared(g, h):  # per axis, the node indices of g that are nodes of h too
        out = []
        for ax, bx in zip(g.axes, h.axes):
            on = np.abs((ax.nodes - bx.lo) / bx.spacing - np.rint((ax.nodes - bx.lo) / bx.spacing)) < 1e-6
            out.append(np.flatnonzero(on))
        return np.ix_(*out)

    ia, ib = shared(ga, gb), shared(gb, ga)
    free = a["nominal"].obstacle[ia] > 0
    for name in ("nominal", "ideal"):
        sa, sb = a[name].tube[ia], b[name].tube[ib]
        shape = " x ".join(str(n) for n in sa.shape)
        print(f"{name}: verdicts agree on {(sa == sb)[free].mean():.2%} of the free states at the {shape} shared "
              f"nodes; {(sa & ~sb)[free].mean():.2%} fail only on the first grid, {(~sa & sb)[free].mean():.2%} only "
              "on the second")
    for run, d in ((args.run, a), (args.other, b)):
        f = d["nominal"].obstacle > 0
        v = d["nominal"].tube & ~d["ideal"].tube & f
        print(f"{run}: vision-induced {v[f].mean():.2%} of the free states")


def summary(args):
    from visreach.analysis.data import from_h5

    datas = from_h5(Path(args.run))
    doomed = np.load(args.doomed) if args.doomed else None
    cam, ideal = datas["nominal"], datas["ideal"]
    free = cam.obstacle > 0
    grid = cam.grid
    iv, io = grid.axes[3].nearest(0.3), grid.axes[4].nearest(0.0)
    for d in (cam, ideal):
        print(f"{d.name}: fails on {d.tube.mean():.2%} of the grid, {d.tube[free].mean():.2%} of the free states, "
              f"{d.tube[..., iv, io][free[..., iv, io]].mean():.2%} of those at v = 0.3, omega = 0")
    vision = cam.tube & ~ideal.tube & free
    print(f"vision-induced (camera fails, expert succeeds): {vision.sum():,} states, {vision[free].mean():.2%} of the free states")
    from visreach.core.loader import load_spec
    from visreach.plugins.policies.waypoint_nav.expert import Expert

    expert = Expert(*spec_layout(load_spec(SPEC, args.set)))
    X, Y = np.meshgrid(grid.coordinates[0], grid.coordinates[1], indexing="ij")
    reach_xy = np.isfinite(expert.cost(np.column_stack([X.ravel(), Y.ravel()]))).reshape(X.shape)
    connected = np.broadcast_to(reach_xy[(...,) + (None,) * (grid.ndim - 2)], grid.shape)
    print(f"free states whose position connects to the goal (the expert's raster): {connected[free].mean():.1%}; "
          f"the expert's tube fails on {ideal.tube[free & connected].mean():.1%} of them, the camera's on "
          f"{cam.tube[free & connected].mean():.1%}")
    if doomed is not None:
        print(f"doomed (no control avoids the obstacles): {doomed[free].mean():.2%} of the free states; "
              f"vision-induced inside it {(vision & doomed).sum():,}, outside it {(vision & ~doomed).sum():,}; "
              f"expert failures outside it {(ideal.tube & free & ~doomed)[free].mean():.2%} of the free states")
    for extra in args.also or ():
        more = np.load(extra)
        print(f"{extra}: {more[free].mean():.1%} of the free states, {more[free & connected].mean():.1%} of those "
              f"connected to the goal, {more[free & ~connected].mean():.1%} of the others")


def main():
    global SPEC
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    for name in ("reach", "doomed", "tube", "field", "hypotheses", "summary", "rooms", "crashes", "resolve",
                 "compare", "building", "waypoints"):
        p = sub.add_parser(name)
        p.add_argument("--set", action="append", default=[], help="spec override KEY=VALUE")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--spec", type=Path, default=SPEC, help="the spec (default specs/waypoint-nav.yaml)")
        if name == "reach":
            p.add_argument("--n", type=int, default=1000)
        if name == "rooms":
            p.add_argument("--n", type=int, default=100)
            p.add_argument("--room", action="append", choices=sorted(ROOM_GOALS), help="only these rooms")
        if name == "doomed":
            p.add_argument("--avoid-only", action="store_true", help="no control avoids the obstacles")
            p.add_argument("--horizon", type=float, default=None)
            p.add_argument("--out", help="save the doomed mask (.npy)")
        if name in ("tube", "field"):
            p.add_argument("run")
            p.add_argument("--n", type=int, default=200)
            p.add_argument("--variant", action="append", help="check only these variants")
        if name == "tube":
            p.add_argument("--balanced", action="store_true",
                           help="half the nodes where the tube says fail, half where it says reach")
            p.add_argument("--doomed", help="a doomed mask from `doomed --out` on the same grid")
            p.add_argument("--json")
        if name == "building":
            p.add_argument("--layout", required=True, help="a building: specs/layouts/NAME.yaml")
            p.add_argument("--goal", type=float, nargs=2, required=True)
            p.add_argument("--weights", help="the network, relative to specs/ (models/...pt)")
            p.add_argument("--n", type=int, default=100)
            p.add_argument("--json")
        if name == "waypoints":
            p.add_argument("run")
            p.add_argument("--hypothesis", required=True, help="a report.hypotheses entry answered in RUN")
        if name == "compare":
            p.add_argument("run")
            p.add_argument("other", help="a run of the spec on another x, y grid")
        if name == "resolve":
            p.add_argument("run")
            p.add_argument("--variant", default="ideal")
            p.add_argument("--solver", action="append", required=True,
                           help="solver as YAML, e.g. '{type: semi-lagrangian, config: {cells: 80}}'; repeatable")
            p.add_argument("--n", type=int, default=200)
        if name == "crashes":
            p.add_argument("run")
            p.add_argument("--n", type=int, default=200)
            p.add_argument("--out", help="save the starts and the rollouts' outcomes (.npz)")
            p.add_argument("--reuse", help="take the rollouts from an earlier --out of the same nodes")
            p.add_argument("--ablate", action="append", default=[],
                           help="spec override KEY=VALUE for a counterfactual rerun of the crashed starts")
        if name == "summary":
            p.add_argument("run")
            p.add_argument("--doomed", help="a doomed mask from `doomed --out` on the same grid")
            p.add_argument("--also", action="append", help="more masks from `doomed --out`: their share of the free states")
        if name == "hypotheses":
            p.add_argument("--images", help="folder for the first and last camera images of each rollout")
            p.add_argument("--only", action="append", choices=sorted(HYPOTHESES), help="run only these")
            p.add_argument("--run", help="a verify run of the spec: also say what its tubes say at each start")
    args = ap.parse_args()
    SPEC = args.spec.resolve()
    {"reach": reach, "doomed": doomed, "tube": tube, "field": field, "hypotheses": hypotheses,
     "summary": summary, "rooms": rooms, "crashes": crashes, "resolve": resolve,
     "compare": compare, "building": building, "waypoints": waypoints}[args.what](args)


if __name__ == "__main__":
    main()
