"""Train the waypoint network on images rendered by the `sapien-indoor` sensor, labelled by the expert.

    python -m visreach.plugins.policies.waypoint_nav.train --out specs/models/waypoint_nav.pt \
        [--layout specs/layouts/office.yaml ...] [--images N] [--test-images N] [--epochs E] [--seed S]

With several --layout (buildings), each is handled on its own in turn and the data sets are joined:
goals are drawn in each layout's rooms marked `split: train` (and, for the held-out error, in the
rooms marked `split: test`, plus --test-goal in the layout named --test-goal-layout); robot poses are
drawn around each goal inside rooms of the same split of the same building, at least the robot's
radius from obstacles and able to reach the goal. --images is split evenly over the buildings with
train rooms, --test-images is per building with test rooms. Each image
is labelled for several goals of its split (and random v, omega), with the expert's waypoint
(`expert.py`). The network is trained with Adam on the CPU; the command prints the train and
held-out errors (position error of the waypoint in m, heading error in deg) and writes the weights
(a state_dict) and a metadata JSON beside them (same name, `.json`).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from visreach.worlds.layout import Layout, load_layout

from .expert import Expert, to_robot_frame, wrap
from .network import WaypointNet

ROOT = Path(__file__).resolve().parents[4]
DEFAULT_LAYOUT = ROOT / "specs" / "layouts" / "office.yaml"
V_MAX, OMEGA_MAX, INFLATE = 0.6, 1.1, 0.18


def _in_rooms(layout: Layout, xy: np.ndarray, split: str) -> np.ndarray:
    idx = layout.room_of(xy)
    allowed = [i for i, r in enumerate(layout.spec.rooms) if r.split == split]
    return np.isin(idx, allowed)


def sample_goals(layout: Layout, split: str, n: int, rng: np.random.Generator, clearance: float = 0.5) -> list:
    rooms = layout.rooms(split)
    if not rooms:
        raise SystemExit(f"the layout has no rooms with split: {split}")
    out = []
    for _ in range(10000):
        r = rooms[rng.integers(len(rooms))]
        p = np.array([[rng.uniform(r.rect[0], r.rect[2]), rng.uniform(r.rect[1], r.rect[3])]])
        if layout.signed_distance(p)[0] > clearance:
            out.append((float(p[0, 0]), float(p[0, 1])))
            if len(out) == n:
                return out
    raise SystemExit(f"could not place {n} goals in the {split} rooms")


def sample_poses(layout: Layout, experts: list[Expert], split: str, n: int, rng, radius: float = 6.0,
                 max_cost: float = 10.0):
    """n poses [n, 3] and the index of the goal each was drawn around."""
    poses, owners = [], []
    while sum(len(p) for p in poses) < n:
        g = rng.integers(len(experts), size=4 * n)
        centres = np.array([experts[i].goal for i in g])
        xy = centres + rng.uniform(-radius, radius, size=(len(g), 2))
        ok = _in_rooms(layout, xy, split)
        ok &= layout.signed_distance(xy) > INFLATE
        costs = np.full(len(g), np.inf)
        for i, e in enumerate(experts):
            m = ok & (g == i)
            if m.any():
                costs[m] = e.cost(xy[m])
        ok &= np.isfinite(costs) & (costs <= max_cost) & (costs > 0)
        th = rng.uniform(-math.pi, math.pi, size=len(g))
        poses.append(np.concatenate([xy, th[:, None]], 1)[ok])
        owners.append(g[ok])
    return np.concatenate(poses)[:n], np.concatenate(owners)[:n]


def label(experts: list[Expert], poses: np.ndarray, owners: np.ndarray, per_image: int, rng):
    """Rows (image index, goal_x, goal_y (robot frame), v, omega, wp_x, wp_y, wp_theta)."""
    rows = []
    for k in range(per_image):
        goal_idx = owners if k == 0 else rng.integers(len(experts), size=len(poses))
        for i, e in enumerate(experts):
            m = np.flatnonzero(goal_idx == i)
            if not len(m):
                continue
            _, robot, valid = e.waypoints(poses[m])
            c = e.cost(poses[m, :2])
            keep = valid & (c <= 12.0)
            m, robot = m[keep], robot[keep]
            g = to_robot_frame(np.repeat(np.array([e.goal]), len(m), 0), poses[m])
            v = rng.uniform(0, V_MAX, len(m))
            om = rng.uniform(-OMEGA_MAX, OMEGA_MAX, len(m))
            rows.append(np.column_stack([m, g, v, om, robot]))
    return np.concatenate(rows).astype(np.float32)


def render(layout_path: Path, poses: np.ndarray, width: int, height: int) -> np.ndarray:
    from visreach.core.contracts import System
    from visreach.plugins.sensors.sapien_indoor import IndoorSensor, IndoorSensorConfig

    system = System(states=("x", "y", "theta"), controls=(), parameters={}, dynamics={}, spec_dir=layout_path.parent,
                    depends_on=("x", "y", "theta"))
    config = IndoorSensorConfig(layout=layout_path, camera={"width": width, "height": height})
    sensor = IndoorSensor(config, system)
    try:
        out = np.empty((len(poses), height, width, 3), dtype=np.uint8)
        for start in range(0, len(poses), 256):
            out[start:start + 256] = sensor.observe(poses[start:start + 256])
        return out
    finally:
        sensor.close()


def _loss(pred, target):
    pos = ((pred[:, :2] - target[:, :2]) ** 2).sum(1)
    ang = 1.0 - torch.cos(pred[:, 2] - target[:, 2])
    return (pos + 0.5 * ang).mean()


def features(net, images, chunk: int = 1024) -> torch.Tensor:
    """The image encoder's features of every image, once (the errors by building and room reuse them)."""
    net.eval()
    with torch.inference_mode():
        return torch.cat([net.encode(torch.from_numpy(images[i:i + chunk])) for i in range(0, len(images), chunk)])


def errors(net, images, rows, feats: torch.Tensor | None = None) -> dict:
    net.eval()
    with torch.inference_mode():
        feats = features(net, images) if feats is None else feats
        r = torch.from_numpy(rows)
        pred = net.waypoint(feats[r[:, 0].long()], r[:, 1:3], r[:, 3], r[:, 4]).numpy()
    t = rows[:, 5:8]
    pos = np.hypot(pred[:, 0] - t[:, 0], pred[:, 1] - t[:, 1])
    ang = np.abs(wrap(pred[:, 2] - t[:, 2]))
    base = np.hypot(t[:, 0], t[:, 1])  # error of always predicting the robot's own position
    return {"waypoint_rmse_m": float(np.sqrt((pos ** 2).mean())), "waypoint_median_m": float(np.median(pos)),
            "heading_rmse_deg": float(np.degrees(np.sqrt((ang ** 2).mean()))),
            "heading_median_deg": float(np.degrees(np.median(ang))),
            "baseline_zero_waypoint_rmse_m": float(np.sqrt((base ** 2).mean())), "labels": int(len(rows))}


def errors_by_room(net, images, rows, poses, layout: Layout, building: np.ndarray | None = None, which: int = 0,
                   feats: torch.Tensor | None = None) -> dict:
    """errors() of the labels of each room's images, {room name: errors}; poses [n_images, 3]; with
    `building` [n_images] only the images of building `which` (the layout)."""
    image = rows[:, 0].astype(np.int64)
    room = layout.room_of(poses[:, :2])[image]
    mine = np.ones(len(rows), bool) if building is None else building[image] == which
    names = {i: r.name for i, r in enumerate(layout.spec.rooms)}
    feats = features(net, images) if feats is None else feats
    return {names.get(int(i), "none"): errors(net, images, rows[mine & (room == i)], feats) for i in np.unique(room[mine])}


def errors_by_building(net, images, rows, building: np.ndarray, names: list[str], feats=None) -> dict:
    """errors() of the labels of each building's images, {layout name: errors}."""
    of = building[rows[:, 0].astype(np.int64)]
    feats = features(net, images) if feats is None else feats
    return {names[int(b)]: errors(net, images, rows[of == b], feats) for b in np.unique(of)}


def jitter(images: torch.Tensor, gen: torch.Generator, strength: float) -> torch.Tensor:
    """Each image's colours changed at random, per channel and overall ([B, H, W, 3], 0-255): another
    building's walls and floors differ from the training ones in colour and brightness more than in shape."""
    b = len(images)
    gain = 1.0 + strength * (2 * torch.rand(b, 1, 1, 3, generator=gen) - 1)
    scale = 1.0 + 0.5 * strength * (2 * torch.rand(b, 1, 1, 1, generator=gen) - 1)
    offset = 40.0 * strength * (2 * torch.rand(b, 1, 1, 1, generator=gen) - 1)
    return (images.float() * gain * scale + offset).clamp(0.0, 255.0)


def train(net, images, rows, epochs, lr, batch, seed, log=print, augment: float = 0.0):
    """Adam over batches of `batch` images with all their labels, so each image is encoded once per step;
    with `augment` > 0, each batch's colours jittered by that strength (`jitter`)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    imgs = torch.from_numpy(images)
    order = np.argsort(rows[:, 0], kind="stable")
    rows = rows[order]
    image_of = rows[:, 0].astype(np.int64)
    starts = np.searchsorted(image_of, np.arange(len(images) + 1))
    r = torch.from_numpy(rows)
    n = len(rows)
    t_start = time.perf_counter()
    gen = torch.Generator().manual_seed(seed)
    for ep in range(epochs):
        net.train()
        perm = rng.permutation(len(images))
        total = 0.0
        for s in range(0, len(perm), batch):
            chosen = perm[s:s + batch]
            row_idx = np.concatenate([np.arange(starts[i], starts[i + 1]) for i in chosen])
            if not len(row_idx):
                continue
            local = np.searchsorted(chosen[np.argsort(chosen)], image_of[row_idx])
            sorted_imgs = chosen[np.argsort(chosen)]
            batch_imgs = imgs[torch.from_numpy(sorted_imgs)]
            feats = net.encode(jitter(batch_imgs, gen, augment) if augment > 0 else batch_imgs)
            b = r[torch.from_numpy(row_idx)]
            pred = net.waypoint(feats[torch.from_numpy(local)], b[:, 1:3], b[:, 3], b[:, 4])
            loss = _loss(pred, b[:, 5:8])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(row_idx)
        sched.step()
        log(f"epoch {ep + 1:3d}/{epochs}: train loss {total / n:.4f} ({time.perf_counter() - t_start:.0f} s)")
    net.eval()
    return net


def training_poses(record: dict, layout_path: Path) -> np.ndarray:
    """The training poses [n, 3] (x m, y m, theta rad) of a weights JSON, reproduced from its arguments
    and seed: `main` draws the goals and then the poses from one generator, and the poses were not
    stored. ValueError where the layout's fingerprint or the reproduced goals differ from the record's
    (then these would not be the poses it was trained on)."""
    args = record["args"]
    layout = load_layout(layout_path)
    if layout.fingerprint != record.get("layout_fingerprint"):
        raise ValueError(f"{layout_path}: not the layout the weights were trained in")
    rng = np.random.default_rng(int(args["seed"]))
    goals = sample_goals(layout, "train", int(args["goals"]), rng)
    if not np.allclose(np.array(goals), np.array(record["train_goals"])):
        raise ValueError("the reproduced training goals differ from the recorded ones")
    sample_goals(layout, "test", int(args["test_goals"]), rng)  # drawn in between, as main draws them
    experts = [Expert(layout, g, inflate=INFLATE, lookahead=float(args["lookahead"])) for g in goals]
    return sample_poses(layout, experts, "train", int(args["images"]), rng)[0]


def coverage_sample(poses: np.ndarray, building: np.ndarray, names: list[str], n: int = 240, seed: int = 0) -> dict:
    """A seeded sample of n training poses, as even over the buildings as they allow, for the JSON record: where
    the network is verified in a building it was not trained in, `explain` renders these in their own
    buildings and compares the failing loop's images with them in the network's features."""
    rng = np.random.default_rng(seed)
    have = [np.flatnonzero(building == b) for b in range(len(names))]
    each = max(1, n // max(1, sum(len(h) > 0 for h in have)))
    rows = []
    for b, idx in enumerate(have):
        for i in np.sort(rng.choice(idx, size=min(each, len(idx)), replace=False)) if len(idx) else []:
            rows.append([b, *(round(float(v), 4) for v in poses[i])])
    return {"buildings": list(names), "poses": rows}


def _print_errors(label: str, e: dict) -> None:
    print(f"  {label:22s}: waypoint RMSE {e['waypoint_rmse_m']:.3f} m (median {e['waypoint_median_m']:.3f}), "
          f"heading RMSE {e['heading_rmse_deg']:.1f} deg (median {e['heading_median_deg']:.1f}), "
          f"{e['labels']} labels; zero-waypoint baseline {e['baseline_zero_waypoint_rmse_m']:.3f} m")


def _building_data(path: Path, layout: Layout, args, rng, n_train: int):
    """One building's goals, poses, labels and images: (train, test), each (goals, poses, rows, images)."""
    def experts_for(goals):
        return [Expert(layout, g, inflate=INFLATE, lookahead=args.lookahead) for g in goals]

    has_train, has_test = bool(layout.rooms("train")), bool(layout.rooms("test"))
    train_goals = sample_goals(layout, "train", args.goals, rng) if has_train and n_train else []
    test_goals = ([tuple(args.test_goal)] if has_test and layout.name == args.test_goal_layout else [])
    test_goals += sample_goals(layout, "test", args.test_goals, rng) if has_test and args.test_images else []
    tr_exp, te_exp = experts_for(train_goals), experts_for(test_goals)
    empty = (np.zeros((0, 3)), np.zeros((0, 8), np.float32))
    tr = (sample_poses(layout, tr_exp, "train", n_train, rng) if tr_exp else (empty[0], None))
    te = (sample_poses(layout, te_exp, "test", args.test_images, rng) if te_exp else (empty[0], None))
    tr_rows = label(tr_exp, *tr, args.labels_per_image, rng) if tr_exp else empty[1]
    te_rows = label(te_exp, *te, args.labels_per_image, rng) if te_exp else empty[1]
    t = time.perf_counter()
    poses = np.concatenate([tr[0], te[0]])
    imgs = render(path, poses, args.width, args.height) if len(poses) else np.zeros((0, args.height, args.width, 3), np.uint8)
    print(f"{layout.name}: {len(train_goals)} + {len(test_goals)} goals, rendered {len(imgs)} images "
          f"({args.width}x{args.height}) in {time.perf_counter() - t:.1f} s", flush=True)
    return ((train_goals, tr[0], tr_rows, imgs[:len(tr[0])]), (test_goals, te[0], te_rows, imgs[len(tr[0]):]))


def _join(parts):
    """Join the buildings' (goals, poses, rows, images): image indices in the rows offset; and the building
    of each image."""
    goals, poses, rows, images, building, offset = [], [], [], [], [], 0
    for b, (g, p, r, im) in enumerate(parts):
        goals.append([list(map(float, x)) for x in g])
        poses.append(p)
        r = r.copy()
        r[:, 0] += offset
        rows.append(r)
        images.append(im)
        building.append(np.full(len(p), b))
        offset += len(p)
    return (goals, np.concatenate(poses), np.concatenate(rows).astype(np.float32), np.concatenate(images),
            np.concatenate(building))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m visreach.plugins.policies.waypoint_nav.train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="weights file to write (.pt); metadata goes beside it (.json)")
    ap.add_argument("--layout", type=Path, action="append", default=None,
                    help="a building (layout file); repeat for several (default: specs/layouts/office.yaml)")
    ap.add_argument("--images", type=int, default=7200, help="training images (train rooms), split over the buildings")
    ap.add_argument("--test-images", type=int, default=400, help="held-out images (test rooms) per building with any")
    ap.add_argument("--goals", type=int, default=20, help="goals in the train rooms, per building")
    ap.add_argument("--test-goals", type=int, default=3, help="random goals in the test rooms per building (besides --test-goal)")
    ap.add_argument("--test-goal", type=float, nargs=2, default=(11.0, 9.5), help="a goal in the test rooms (the spec's)")
    ap.add_argument("--test-goal-layout", default="office", help="the layout (by name) --test-goal lies in")
    ap.add_argument("--labels-per-image", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--batch", type=int, default=48, help="images per step (with all their labels)")
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--height", type=int, default=64)
    ap.add_argument("--lookahead", type=float, default=1.0, help="expert look-ahead along the optimal path (m)")
    ap.add_argument("--augment", type=float, default=0.0,
                    help="colour jitter while training: per-channel gain 1 +- A, brightness 1 +- A/2, offset +- 40 A (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--data", type=Path, default=None, help="cache of the rendered data set (.npz); reused if present")
    args = ap.parse_args(argv)
    args.layout = args.layout or [DEFAULT_LAYOUT]
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    layouts = [load_layout(p) for p in args.layout]
    names = [lay.name for lay in layouts]
    if len(set(names)) != len(names):
        raise SystemExit(f"the buildings' layout names repeat: {names}")
    rng = np.random.default_rng(args.seed)

    if args.data and args.data.exists():
        d = np.load(args.data)
        tr_img, tr_rows, te_img, te_rows = d["tr_img"], d["tr_rows"], d["te_img"], d["te_rows"]
        train_goals, test_goals = d["train_goals"].tolist(), d["test_goals"].tolist()
        # older caches hold no poses: then there are no errors by room; and one building
        tr_pose, te_pose = (d["tr_pose"], d["te_pose"]) if "tr_pose" in d else (None, None)
        tr_bld = d["tr_building"] if "tr_building" in d else np.zeros(len(tr_img), int)
        te_bld = d["te_building"] if "te_building" in d else np.zeros(len(te_img), int)
        if "tr_building" not in d:
            train_goals, test_goals = [train_goals], [test_goals]
        else:
            train_goals, test_goals = json.loads(str(d["train_goals_json"])), json.loads(str(d["test_goals_json"]))
        print(f"data set read from {args.data}")
    else:
        n_train = [bool(lay.rooms("train")) for lay in layouts]
        per = [args.images // max(1, sum(n_train)) if t else 0 for t in n_train]
        built = [_building_data(p, lay, args, rng, n) for p, lay, n in zip(args.layout, layouts, per)]
        train_goals, tr_pose, tr_rows, tr_img, tr_bld = _join([b[0] for b in built])
        test_goals, te_pose, te_rows, te_img, te_bld = _join([b[1] for b in built])
        print(f"expert, labels and renders in {time.perf_counter() - t0:.1f} s")
        if args.data:
            args.data.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(args.data, tr_img=tr_img, tr_rows=tr_rows, te_img=te_img, te_rows=te_rows,
                                tr_pose=tr_pose, te_pose=te_pose, tr_building=tr_bld, te_building=te_bld,
                                train_goals=np.zeros(0), test_goals=np.zeros(0),
                                train_goals_json=json.dumps(train_goals), test_goals_json=json.dumps(test_goals))
    print(f"labels: {len(tr_rows)} train ({len(tr_img)} images), {len(te_rows)} held-out ({len(te_img)} images)")
    torch.manual_seed(args.seed)
    net = WaypointNet((args.height, args.width), V_MAX, OMEGA_MAX)
    t1 = time.perf_counter()
    train(net, tr_img, tr_rows, args.epochs, args.lr, args.batch, args.seed, augment=args.augment)
    t2 = time.perf_counter()
    tr_f, te_f = features(net, tr_img), features(net, te_img)
    tr_err, te_err = errors(net, tr_img, tr_rows, tr_f), (errors(net, te_img, te_rows, te_f) if len(te_rows) else {})
    _print_errors("train", tr_err)
    if te_err:
        _print_errors("held-out", te_err)
    by_building = {"train": errors_by_building(net, tr_img, tr_rows, tr_bld, names, tr_f),
                   "test": errors_by_building(net, te_img, te_rows, te_bld, names, te_f) if len(te_rows) else {}}
    for split, got in by_building.items():
        for name, e in got.items():
            _print_errors(f"{split} {name}", e)
    by_room = {}
    if tr_pose is not None:
        for b, lay in enumerate(layouts):
            by_room.update(errors_by_room(net, tr_img, tr_rows, tr_pose, lay, tr_bld, b, tr_f))
            if len(te_rows):
                by_room.update(errors_by_room(net, te_img, te_rows, te_pose, lay, te_bld, b, te_f))
        for name, e in by_room.items():
            _print_errors(name, e)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(net.state_dict(), args.out)
    one = len(layouts) == 1
    meta = {
        "network": "WaypointNet", "image_hw": [args.height, args.width],
        "layout": str(args.layout[0].name) if one else [str(p.name) for p in args.layout],
        "layout_fingerprint": layouts[0].fingerprint if one else {lay.name: lay.fingerprint for lay in layouts},
        "train_rooms": [r.name for lay in layouts for r in lay.rooms("train")],
        "test_rooms": [r.name for lay in layouts for r in lay.rooms("test")],
        "train_goals": train_goals[0] if one else dict(zip(names, train_goals)),
        "test_goals": test_goals[0] if one else dict(zip(names, test_goals)),
        "expert": {"method": "fast marching (scikit-fmm) on a 0.05 m raster", "inflate_m": INFLATE,
                   "lookahead_m": args.lookahead, "clearance_m": 0.3},
        "recipe": {"images_per_building": {n: int((tr_bld == b).sum()) for b, n in enumerate(names)},
                   "labels_per_image": args.labels_per_image, "epochs": args.epochs, "augment": args.augment, "optimizer": "Adam, cosine schedule",
                   "lr": args.lr, "batch_images": args.batch, "image_hw": [args.height, args.width], "seed": args.seed},
        "train_errors": tr_err, "test_errors": te_err, "errors_by_building": by_building, "errors_by_room": by_room,
        **({"coverage_sample": coverage_sample(tr_pose, tr_bld, names, seed=args.seed)}
           if tr_pose is not None and not one else {}),
        "args": {k: ([str(x) for x in v] if isinstance(v, list) and v and isinstance(v[0], Path) else
                     str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "timings_s": {"total": round(time.perf_counter() - t0, 1), "training": round(t2 - t1, 1)},
        "command": "python -m visreach.plugins.policies.waypoint_nav.train " + " ".join(sys.argv[1:] if argv is None else argv),
        "torch": torch.__version__, "python": platform.python_version(),
    }
    args.out.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {args.out} and {args.out.with_suffix('.json')} ({time.perf_counter() - t0:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
