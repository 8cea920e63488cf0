"""Closed-loop data aggregation (DAgger, Ross et al. 2011) for the waypoint network.

A network trained only on poses the expert chose has never seen the states its own errors lead to,
so its errors compound in closed loop. Each round here rolls the current network out with the camera
in the TRAINING buildings, labels a sub-sample of the states it visited with the expert's waypoint,
adds them to the data set and retrains (warm start):

    python -m visreach.plugins.policies.waypoint_nav.dagger --work DIR \
        --init specs/models/waypoint_nav_buildings.pt --rounds 3 [--only collect|train]

The initial network's JSON (beside --init) names the buildings, their training goals and the data
cache (`--data`) it was trained on. A round k is two steps, each cached in DIR so that an interrupted
run loses at most the step it was in: `round_k.npz` (the collected states, labels and images) and
`round_k.pt` + `.json` (the network trained on the initial data and rounds 1..k, and its record).
A step whose file exists is skipped; `--only` runs the next missing step of that kind and stops.

Rollouts: the shipped spec's closed loop (specs/waypoint-nav.yaml: its camera, planner limits, RK4 with
the control held 0.1 s, goal disc and obstacle inflation) moved to the building and goal, from seeded
free starts in the building's train rooms (any heading, v = 0.3, omega = 0) connected to one of its
training goals. A layout with no train rooms (the held-out studio) is refused, and visited states
outside the train rooms (the office's test room) are dropped, so nothing held out enters the data.
Each kept state is labelled with the goal of its rollout and its own v and omega.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from visreach.core.errors import UserError
from visreach.worlds.layout import Layout, load_layout

from .expert import Expert, to_robot_frame
from .train import INFLATE, _in_rooms

ROOT = Path(__file__).resolve().parents[4]
SPEC = ROOT / "specs" / "waypoint-nav.yaml"
HORIZON, DT, V_START = 25.0, 0.1, 0.3


@dataclass(frozen=True)
class Collected:
    """States visited by the network's rollouts in one building, labelled by the expert."""

    poses: np.ndarray  # [n, 3] x, y, theta of each kept state (one image each)
    rows: np.ndarray  # [n, 8] (image index, goal_x, goal_y (robot frame), v, omega, wp_x, wp_y, wp_theta)
    images: np.ndarray  # [n, H, W, 3] uint8, the camera's image at each pose
    goals: np.ndarray  # [n, 2] the goal (world frame) of the rollout each state was visited in
    stats: dict  # rollouts, reached, crashed, visited and kept states


def closed_loop(layout_path: Path, goal, weights: Path):
    """The shipped spec's camera loop (visreach.core.simulate.ClosedLoop) in another building, towards goal."""
    from visreach.core.loader import load_spec
    from visreach.core.simulate import ClosedLoop

    layout = load_layout(layout_path)
    (gx, gy), (x0, y0, x1, y1) = goal, layout.bounds
    rel = str(Path(layout_path).resolve())
    over = [f"goal=(x - {gx})**2 + (y - {gy})**2 <= 0.3**2", f"policy.config.goal=[{gx}, {gy}]",
            f"variants.ideal.policy.config.goal=[{gx}, {gy}]", f"sensor.config.layout={rel}",
            f"obstacles.config.layout={rel}", f"variants.ideal.policy.config.layout={rel}",
            f"system.states.x.range=[{x0}, {x1}]", f"system.states.y.range=[{y0}, {y1}]",
            f"policy.config.weights={Path(weights).resolve()}",
            "report.hypotheses=[]"]  # the spec's hypothesis boxes lie in the office, outside this building
    return ClosedLoop(load_spec(SPEC, over).base)


def train_starts(layout: Layout, expert: Expert, n: int, rng: np.random.Generator) -> np.ndarray:
    """n seeded states [n, 5] in the train rooms, clear of the inflated obstacles, connected to the goal."""
    x0, y0, x1, y1 = layout.bounds
    pts = []
    for _ in range(1000):
        xy = rng.uniform((x0, y0), (x1, y1), size=(8 * n, 2))
        ok = _in_rooms(layout, xy, "train") & (layout.signed_distance(xy) > INFLATE)
        ok &= np.isfinite(expert.cost(xy)) & (np.hypot(xy[:, 0] - expert.goal[0], xy[:, 1] - expert.goal[1]) > 0.3)
        pts.extend(xy[ok].tolist())
        if len(pts) >= n:
            break
    else:
        raise UserError(f"{layout.name}: found no free start in the train rooms connected to the goal {expert.goal}")
    xy = np.array(pts[:n])
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n), np.full(n, V_START), np.zeros(n)])


def _visited(loop, states: np.ndarray) -> np.ndarray:
    """[T, B] True where the rollout was still going at that step (neither crashed nor at the goal
    before it); the step that ends a rollout is not a state the network acted in."""
    T, B, _ = states.shape
    ended = np.zeros((T, B), bool)
    for k in range(T):
        s = states[k]
        ended[k] = loop.failing(s) | loop.reached_goal(s)
    return ~np.maximum.accumulate(ended, axis=0)


def collect(layout_path: Path, goals, weights: Path, starts_per_goal: int, every: int, rng: np.random.Generator,
            lookahead: float = 1.0, log=print) -> Collected:
    """Roll the network (weights) out towards each goal from starts_per_goal seeded free starts in the
    building's train rooms; keep every `every`-th visited state (seeded offset per rollout) that lies in
    a train room and from which the expert reaches the goal; label each with the expert's waypoint."""
    from .train import render

    layout = load_layout(layout_path)
    if not layout.rooms("train"):
        raise UserError(f"{layout.name}: the layout has no train rooms (a held-out building); DAgger rolls the "
                        "network out only in training buildings")
    poses, rows, goals_of, stats = [], [], [], {"rollouts": 0, "reached": 0, "crashed": 0, "visited_states": 0}
    for goal in goals:
        expert = Expert(layout, tuple(goal), inflate=INFLATE, lookahead=lookahead)
        x0 = train_starts(layout, expert, starts_per_goal, rng)
        loop = closed_loop(layout_path, goal, weights)
        try:
            r = loop.rollout(x0, horizon=HORIZON, dt=DT, hold=True, live_only=True)
            live = _visited(loop, r.states)
        finally:
            loop.close()
        stats["rollouts"] += len(x0)
        stats["reached"] += int((~r.failed).sum())
        stats["crashed"] += int(np.isfinite(r.failure_time).sum())
        stats["visited_states"] += int(live.sum())
        offset = rng.integers(every, size=len(x0))
        step = np.arange(len(r.states))[:, None]
        keep = live & ((step - offset[None, :]) % every == 0)
        s = r.states[keep]  # [k, 5]
        s = s[_in_rooms(layout, s[:, :2], "train")]
        _, robot, valid = expert.waypoints(s[:, :3])
        s, robot = s[valid], robot[valid]
        g = to_robot_frame(np.repeat(np.array([goal], float), len(s), 0), s[:, :3])
        poses.append(s[:, :3])
        goals_of.append(np.repeat(np.array([goal], float), len(s), 0))
        rows.append(np.column_stack([np.zeros(len(s)), g, s[:, 3], s[:, 4], robot]))
        log(f"  {layout.name} goal ({goal[0]:.2f}, {goal[1]:.2f}): {len(x0)} rollouts, reached "
            f"{int((~r.failed).sum())}, crashed {int(np.isfinite(r.failure_time).sum())}; "
            f"{int(live.sum())} states visited, {len(s)} labelled", flush=True)
    poses = np.concatenate(poses)
    rows = np.concatenate(rows).astype(np.float32)
    rows[:, 0] = np.arange(len(rows))
    images = render(Path(layout_path), poses, 64, 64)
    stats["labelled"] = int(len(rows))
    return Collected(poses, rows, images, np.concatenate(goals_of), stats)


# -- the rounds ----------------------------------------------------------------------------------

def _record(init: Path) -> dict:
    path = init.with_suffix(".json")
    if not path.is_file():
        raise UserError(f"--init {init}: no record {path.name} beside it (it names the buildings and the data)")
    return json.loads(path.read_text())


def _base_data(path: Path):
    if not path.is_file():
        raise UserError(f"--data {path}: the initial network's data cache does not exist; rebuild it with the "
                        "training command in the record beside --init")
    d = np.load(path)
    return {k: d[k] for k in ("tr_img", "tr_rows", "te_img", "te_rows", "tr_building", "te_building")}


def _round_data(work: Path, k: int):
    d = np.load(work / f"round_{k}.npz")
    return d["images"], d["rows"], d["building"], json.loads(str(d["stats"]))


def aggregate(base: dict, work: Path, k: int):
    """The initial training data joined with rounds 1..k of `work`: (images, rows, building of each
    image, images per round); each round's image indices in its rows moved past the images before it."""
    imgs, rows, bld = [base["tr_img"]], [base["tr_rows"]], [base["tr_building"]]
    offset, sizes = len(base["tr_img"]), []
    for j in range(1, k + 1):
        im, r, b, _ = _round_data(work, j)
        r = r.copy()
        r[:, 0] += offset
        offset += len(im)
        imgs.append(im)
        rows.append(r)
        bld.append(b)
        sizes.append(int(len(im)))
    return np.concatenate(imgs), np.concatenate(rows), np.concatenate(bld), sizes


def collect_round(args, record: dict, k: int, names: list[str], layouts: dict[str, Path]) -> None:
    weights = args.init if k == 1 else args.work / f"round_{k - 1}.pt"
    rng = np.random.default_rng([args.seed, k])
    t = time.perf_counter()
    imgs, rows, building, poses, goals_of, stats = [], [], [], [], [], {}
    offset = 0
    for name in args.building:
        goals = record["train_goals"][name]
        pick = rng.choice(len(goals), size=min(args.goals, len(goals)), replace=False)
        print(f"round {k}: rolling out {weights.name} in {name}", flush=True)
        got = collect(layouts[name], [goals[i] for i in pick], weights, args.starts, args.every, rng)
        r = got.rows.copy()
        r[:, 0] += offset
        offset += len(got.images)
        imgs.append(got.images)
        rows.append(r)
        building.append(np.full(len(got.images), names.index(name)))
        poses.append(got.poses)
        goals_of.append(got.goals)
        stats[name] = got.stats
        print(f"round {k}: {name}: {got.stats} ({time.perf_counter() - t:.0f} s)", flush=True)
    tmp = args.work / f"round_{k}.tmp.npz"
    np.savez_compressed(tmp, images=np.concatenate(imgs), rows=np.concatenate(rows), building=np.concatenate(building),
                        poses=np.concatenate(poses), goals=np.concatenate(goals_of),
                        stats=json.dumps({"by_building": stats, "weights": weights.name,
                                          "seconds": round(time.perf_counter() - t, 1)}))
    tmp.replace(args.work / f"round_{k}.npz")  # whole or absent: an interrupted collection is redone


def train_round(args, record: dict, k: int, names: list[str]) -> None:
    import torch

    from .policy import load_network
    from .train import errors, errors_by_building, features, train

    base = _base_data(args.data)
    tr_img, tr_rows, tr_bld, sizes = aggregate(base, args.work, k)
    print(f"round {k}: training on {len(tr_img)} images ({len(base['tr_img'])} initial + rounds {sizes}), "
          f"{len(tr_rows)} labels", flush=True)
    start = args.init if k == 1 else args.work / f"round_{k - 1}.pt"
    net = load_network(start)  # warm start from the previous round's network
    t = time.perf_counter()
    train(net, tr_img, tr_rows, args.epochs, args.lr, args.batch, args.seed + k,
          log=lambda s: print(f"round {k}: {s}", flush=True), augment=args.augment)
    seconds = time.perf_counter() - t
    te_img, te_rows, te_bld = base["te_img"], base["te_rows"], base["te_building"]
    tr_f, te_f = features(net, tr_img), features(net, te_img)
    rec = {"round": k, "warm_start": start.name, "images": int(len(tr_img)), "labels": int(len(tr_rows)),
           "dagger_images_per_round": sizes, "epochs": args.epochs, "augment": args.augment, "lr": args.lr,
           "batch_images": args.batch,
           "training_s": round(seconds, 1),
           "train_errors": errors(net, tr_img, tr_rows, tr_f), "test_errors": errors(net, te_img, te_rows, te_f),
           "errors_by_building": {"train": errors_by_building(net, tr_img, tr_rows, tr_bld, names, tr_f),
                                  "test": errors_by_building(net, te_img, te_rows, te_bld, names, te_f)}}
    for split, got in rec["errors_by_building"].items():
        for name, e in got.items():
            print(f"round {k}: {split} {name}: waypoint RMSE {e['waypoint_rmse_m']:.3f} m, heading RMSE "
                  f"{e['heading_rmse_deg']:.1f} deg ({e['labels']} labels)", flush=True)
    tmp = args.work / f"round_{k}.tmp.pt"
    torch.save(net.state_dict(), tmp)
    (args.work / f"round_{k}.json").write_text(json.dumps(rec, indent=1) + "\n")
    tmp.replace(args.work / f"round_{k}.pt")  # the weights last: a round with weights has its record


def ship(args, record: dict) -> None:
    """--ship K: round K's weights to --out, with the record of every round (and, from --reach
    ROUND=JSON, the held-out closed-loop reach that scripts/indoor_check.py building --json measured)."""
    import shutil

    k = args.ship
    reach = {}
    for item in args.reach or []:
        r, _, path = item.partition("=")
        reach[int(r)] = json.loads(Path(path).read_text())
    rounds = []
    for j in range(1, args.rounds + 1):
        if not (args.work / f"round_{j}.pt").is_file():
            break
        _, _, _, stats = _round_data(args.work, j)
        rounds.append({"collected": stats, "trained": json.loads((args.work / f"round_{j}.json").read_text()),
                       "held_out_closed_loop": reach.get(j)})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(args.work / f"round_{k}.pt", args.out)
    meta = {"network": "WaypointNet", "image_hw": record["image_hw"], "shipped_round": k,
            "method": "DAgger: rollouts of the current network (camera closed loop) in the training buildings, "
                      "the visited states labelled by the expert, aggregated, warm-start retraining",
            "initial": {"weights": args.init.name, "recipe": record["recipe"], "command": record.get("command"),
                        "errors_by_building": record.get("errors_by_building"),
                        "held_out_closed_loop": reach.get(0)},
            "layout": record["layout"], "layout_fingerprint": record["layout_fingerprint"],
            "train_rooms": record["train_rooms"], "test_rooms": record["test_rooms"],
            "train_goals": record["train_goals"], "test_goals": record["test_goals"], "expert": record["expert"],
            "dagger": {"buildings": args.building, "goals_per_building": args.goals, "starts_per_goal": args.starts,
                       "every_nth_state": args.every, "start_state": f"free, in the train rooms, any heading, "
                       f"v = {V_START}, omega = 0", "horizon_s": HORIZON, "dt_s": DT, "seed": args.seed},
            "rounds": rounds,
            "held_out_closed_loop_command": "python scripts/indoor_check.py building --layout studio --goal 6 4.5 "
                                            "--weights WEIGHTS --n 100 --json JSON (per round, --reach ROUND=JSON)",
            "command": "python -m visreach.plugins.policies.waypoint_nav.dagger " + " ".join(sys.argv[1:])}
    args.out.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {args.out} (round {k}) and {args.out.with_suffix('.json')}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m visreach.plugins.policies.waypoint_nav.dagger", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, required=True, help="folder of the rounds' data and weights (the cache)")
    ap.add_argument("--init", type=Path, required=True, help="the initial weights (.pt, its record .json beside it)")
    ap.add_argument("--data", type=Path, default=None, help="the initial data cache (default: the record's --data)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", choices=("collect", "train"), help="run only the next missing step of this kind")
    ap.add_argument("--building", action="append", default=None,
                    help="a training building by layout name (default: those of the record with training images)")
    ap.add_argument("--goals", type=int, default=8, help="training goals per building and round (from the record)")
    ap.add_argument("--starts", type=int, default=8, help="seeded free starts per goal")
    ap.add_argument("--every", type=int, default=4, help="keep every n-th visited state")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--augment", type=float, default=0.0, help="colour jitter while training (as train --augment)")
    ap.add_argument("--batch", type=int, default=48)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--ship", type=int, help="write round K's weights to --out with the record of all rounds")
    ap.add_argument("--out", type=Path, help="with --ship: the weights file to write (.pt, record .json beside it)")
    ap.add_argument("--reach", action="append", help="with --ship: ROUND=JSON from indoor_check.py building --json")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    record = _record(args.init)
    names = [Path(p).stem for p in record["layout"]]
    layouts = {Path(p).stem: (ROOT / "specs" / "layouts" / Path(p).name) for p in record["layout"]}
    args.building = args.building or [n for n, c in record["recipe"]["images_per_building"].items() if c]
    for name in args.building:
        if name not in layouts:
            raise UserError(f"--building {name}: not one of the record's buildings ({', '.join(names)})")
        if not load_layout(layouts[name]).rooms("train"):
            raise UserError(f"--building {name}: it has no train rooms (held out); DAgger uses training buildings only")
    args.data = args.data or Path(record["args"]["data"])
    args.work.mkdir(parents=True, exist_ok=True)
    if args.ship is not None:
        if args.out is None:
            raise UserError("--ship needs --out")
        ship(args, record)
        return 0
    for k in range(1, args.rounds + 1):
        if not (args.work / f"round_{k}.npz").is_file() and args.only != "train":
            if k > 1 and not (args.work / f"round_{k - 1}.pt").is_file():
                print(f"round {k}: round {k - 1} is not trained yet (run --only train)")
                return 0
            collect_round(args, record, k, names, layouts)
            if args.only:
                return 0
        if not (args.work / f"round_{k}.pt").is_file() and args.only != "collect":
            if not (args.work / f"round_{k}.npz").is_file():
                print(f"round {k}: no collected data yet (run --only collect)")
                return 0
            train_round(args, record, k, names)
            if args.only:
                return 0
    print(f"all {args.rounds} rounds are in {args.work}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
