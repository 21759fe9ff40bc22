"""Convert one ETH/UCY pedestrian scene into own-data directories (train / val / test, split by time).

The scenes are the usual overhead pedestrian-tracking benchmarks, as shipped by the OpenTraj
collection (github.com/crowdbotp/OpenTraj, snapshot commit 97ec1d5e1b579f26febeaa9083705952deac338a,
folders ``datasets/ETH/seq_eth``, ``datasets/ETH/seq_hotel``, ``datasets/UCY/zara01``,
``datasets/UCY/zara02``, ``datasets/UCY/students03``). Copy a scene's raw files to ``--raw``; this
script never downloads anything and the data is not committed anywhere (it lives under /work/data).

Licence / terms, as stated in that repository:

* OpenTraj's own ``LICENSE.txt`` is MIT (Copyright (c) 2020-2021 Javad Amirian and contributors); it
  covers the toolkit, not the third-party datasets it redistributes.
* ETH (BIWI Walking Pedestrians, "EWAP"), ``datasets/ETH/README.md``: "No license information is
  available with this dataset."; cite Pellegrini, Ess, Schindler, Van Gool, "You'll never walk alone:
  Modeling social behavior for multi-target tracking", ICCV 2009.
* UCY (Crowds-by-Example), ``datasets/UCY/README.md``: "Disclaimer by authors: These data is free for
  use, as long as the authors give credit to the original uploaders."; cite Lerner, Chrysanthou,
  Lischinski, "Crowds by example", Computer Graphics Forum 26(3), 2007.

Raw files read from ``--raw``: ``obsmat.txt`` (one line per observation: frame, pedestrian id, pos_x,
pos_z, pos_y, v_x, v_z, v_y; positions in metres, 2.5 Hz; pos_z and the velocities are not used), a
reference image (``reference.png``, a video frame; ``--image`` picks another, e.g. ``bg.png``), the
homography (see below) and, where the scene has one, the obstacle mask ``map.png`` (ETH: same pixels as
the reference image; > 127 is an obstacle).

**The homography's convention** (checked empirically; the script prints the check every run). The
shipped ``H.txt`` maps image -> world, so its inverse maps world (x, y, 1) to (a, b, w). For every scene
used here (a/w, b/w) is (row, col), not (col, row):

* seq_eth: both orders put every point inside the 640x480 image, so the obstacle mask decides: with
  (row, col) no track touches a wall pixel of ``map.png`` (the tracks run down the walkway between the
  two walls), with (col, row) 81 % of the tracks cross a wall (4.9 % of their segments).
* seq_hotel: (row, col) puts 99.8 % of the points inside the 720x576 image, on the pavement along the
  street, and 0.3 % of the tracks touch an obstacle (a tree or the bench); (col, row) 82.7 % and 3.3 %.
* zara01: (row, col) 99.9 % inside, (col, row) 82.2 %. Independently, inv(H.txt) as (row, col) equals
  (H/2 - y_vsp, W/2 + x_vsp) to a median 2.2 px, where (x_vsp, y_vsp) are the raw UCY annotation's
  pixel coordinates (``annotation.vsp``: origin at the frame centre, y up), matched to obsmat.txt by
  spline index = pedestrian id - 1 and interpolated to the obsmat frames.
* students03 ("univ"): obsmat.txt was made with ``H-old.txt`` (its ``px2ground.py``); (row, col) puts
  99.4 % inside, (col, row) 73.1 %, and it matches the annotation's pixels to a median 2.1 px. Its
  ``H.txt`` does not fit its obsmat.txt (points 600+ px off the image).
* zara02: ``H.txt`` is a copy of zara01's and puts the tracks 720 px left of the image; ``H-old.txt``
  as (row, col) puts 99.6 % inside, as (col, row) 86.7 %. Its reference image is zara01's view pixel
  for pixel (image correlation peaks at shift 0). With H-old the tracks lie in the same band as zara01's (rows 284 /
  385 / 449 at the 10th / 50th / 90th percentile; zara01 287 / 377 / 445) and, like zara01's, none
  crosses the parked car at the top right (0 positions in cols 470-560, rows 150-290). The zara02
  annotation file's pixels are 50 rows above that (H-old is off them by a median +49.5 rows, and
  fitted to them 120 positions land on the car's bonnet), so its vsp is not used; ``--homography
  vsp`` fits a homography (normalised DLT) to the annotation's pixels for anyone who wants it.

Pixel indices of a shipped H are the pixel centres, so the written ``world_to_pixel`` adds half a pixel
(pixel (r, c) covers [c, c + 1) x [r, r + 1), the own-data convention) and is scaled so that w > 0.

Output, for each of OUT/train, OUT/val, OUT/test:

* ``maps/SCENE.npy``: float32 [H, W, C] at the image's pixel resolution: red, green, blue in [0, 1]
  and, where the scene has an obstacle mask, ``obstacle`` (1 = obstacle); ``channels.txt`` names them.
* ``maps/SCENE.transform.json``: ``{"world_to_pixel": [[...3x3...]], "cell": CELL}``.
* ``paths.csv``: ``path,map,x,y,t``: one line per kept observation, x and y in metres (the dataset's
  world frame), t the frame number; path id SCENE_PEDID.

With ``--cells`` (for a reader without world coordinates) the map is written already pooled
(``maps/SCENE.npy`` of ceil(H / cell) x ceil(W / cell) cells, the mean per band) and ``paths.csv`` is
``path,map,row,col``, one line per kept observation (repeats are left in: ``--drop-repeats``). Checked
against deepirl's own reader of the default output (``load_dataset``, commit 7c2d682): the same maps
and, with ``fill_gaps`` and ``drop_repeats``, the same cells for every path of the five scenes.

**Dropped data, counted and printed:** positions whose pixel falls outside the image (the loader
refuses points off the map, so they are dropped here), then pedestrians observed in fewer than 2
distinct grid cells after pooling (a path needs a start and a different goal). The split is by time
over the kept pedestrians: ordered by first frame (then id), the first ``--split`` [0] fraction train,
the next [1] val, the rest test.

``--picture PNG`` draws every kept track on the reference image (matplotlib).

Usage::

    python bench/pedestrian_data.py --raw /work/data/raw/seq_eth --scene eth --out /work/data/eth
    python bench/pedestrian_data.py --raw /work/data/raw/zara02 --scene zara02 --out /work/data/zara02 \\
        --picture /work/data/zara02_tracks.png
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

#: Defaults per known scene (the raw folder's name or --scene): homography source and pixel order.
PRESETS = {
    "eth": {"homography": "H.txt", "order": "rowcol"},
    "seq_eth": {"homography": "H.txt", "order": "rowcol"},
    "hotel": {"homography": "H.txt", "order": "rowcol"},
    "seq_hotel": {"homography": "H.txt", "order": "rowcol"},
    "zara01": {"homography": "H.txt", "order": "rowcol"},
    "zara02": {"homography": "H-old.txt", "order": "rowcol"},
    "univ": {"homography": "H-old.txt", "order": "rowcol"},
    "students03": {"homography": "H-old.txt", "order": "rowcol"},
}


# --- reading ------------------------------------------------------------------------------------------

def read_obsmat(path: Path) -> np.ndarray:
    """[n, 4] float64 of (frame, id, x, y), sorted by id then frame, exact duplicates removed."""
    raw = np.loadtxt(path, ndmin=2)
    if raw.shape[1] < 5:
        raise SystemExit(f"{path}: expected >= 5 columns (frame id pos_x pos_z pos_y ...), got {raw.shape[1]}")
    obs = raw[:, [0, 1, 2, 4]]
    order = np.lexsort((obs[:, 0], obs[:, 1]))
    obs = obs[order]
    keep = np.ones(len(obs), bool)
    keep[1:] = np.any(obs[1:, :2] != obs[:-1, :2], axis=1)  # one position per (id, frame)
    return obs[keep]


def read_image(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), np.float64) / 255.0


def read_mask(path: Path, shape: tuple[int, int]) -> np.ndarray:
    from PIL import Image

    mask = np.asarray(Image.open(path).convert("L"))
    if mask.shape != shape:
        raise SystemExit(f"{path}: obstacle mask is {mask.shape[1]}x{mask.shape[0]} pixels, the image "
                         f"{shape[1]}x{shape[0]}")
    return (mask > 127).astype(np.float64)


def read_vsp(path: Path) -> list[np.ndarray]:
    """The UCY annotation's splines: per spline [k, 3] of (x, y, frame), x right, y up, origin at the
    frame centre."""
    splines: list[list[list[float]]] = []
    for line in path.read_text().splitlines():
        if "the number of splines" in line:
            continue
        if "Num of control points" in line:
            splines.append([])
            continue
        if " - " in line:
            line = line[:line.find(" - ")]
        entries = line.split()
        if len(entries) == 4 and splines:
            splines[-1].append([float(entries[0]), float(entries[1]), float(entries[2])])
    return [np.array(s) for s in splines]


# --- homographies -------------------------------------------------------------------------------------

def project(matrix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """[n, 2] of (col, row) pixel coordinates (continuous) of world points under ``matrix``."""
    p = np.c_[xy, np.ones(len(xy))] @ matrix.T
    return p[:, :2] / p[:, 2:3]


def from_shipped(h_image_to_world: np.ndarray, order: str) -> np.ndarray:
    """world_to_pixel from a shipped image->world H whose pixel indices are pixel centres."""
    inverse = np.linalg.inv(h_image_to_world)
    swap = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) if order == "rowcol" else np.eye(3)
    half = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
    return half @ swap @ inverse


def fit_homography(world: np.ndarray, pixel: np.ndarray) -> np.ndarray:
    """DLT (normalised, least squares) homography taking world [n, 2] to pixel (col, row) [n, 2]."""
    def normaliser(p):
        mean, scale = p.mean(0), np.sqrt(2) / np.sqrt(((p - p.mean(0)) ** 2).sum(1)).mean()
        return np.array([[scale, 0, -scale * mean[0]], [0, scale, -scale * mean[1]], [0, 0, 1]])

    tw, tp = normaliser(world), normaliser(pixel)
    a = np.c_[world, np.ones(len(world))] @ tw.T
    b = np.c_[pixel, np.ones(len(pixel))] @ tp.T
    rows = []
    for (x, y, _), (u, v, _) in zip(a, b):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vt = np.linalg.svd(np.array(rows))
    h = vt[-1].reshape(3, 3)
    return np.linalg.inv(tp) @ h @ tw


def vsp_pairs(splines: list[np.ndarray], obs: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(world [n, 2], pixel (col, row) [n, 2]) pairs: spline i is pedestrian id i + 1, its control
    points interpolated linearly to the obsmat frames inside its span; pixel = (W/2 + x, H/2 - y) + 0.5."""
    height, width = shape
    world, pixel = [], []
    for i, spline in enumerate(splines):
        rows = obs[obs[:, 1] == i + 1]
        if len(spline) < 2 or not len(rows):
            continue
        frames = rows[:, 0]
        inside = (frames >= spline[0, 2]) & (frames <= spline[-1, 2])
        if not inside.any():
            continue
        x = np.interp(frames[inside], spline[:, 2], spline[:, 0])
        y = np.interp(frames[inside], spline[:, 2], spline[:, 1])
        world.append(rows[inside][:, 2:4])
        pixel.append(np.c_[width / 2 + x + 0.5, height / 2 - y + 0.5])
    if not world:
        raise SystemExit("annotation.vsp: no spline matches an obsmat pedestrian (spline i = id i + 1)")
    return np.vstack(world), np.vstack(pixel)


def fit_vsp(raw: Path, obs: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, str]:
    world, pixel = vsp_pairs(read_vsp(raw / "annotation.vsp"), obs, shape)
    matrix = fit_homography(world, pixel)
    resid = np.sqrt(((project(matrix, world) - pixel) ** 2).sum(1))
    good = resid < max(5.0, 3 * np.median(resid))  # drop mismatched spline/id pairs, refit
    matrix = fit_homography(world[good], pixel[good])
    resid = np.sqrt(((project(matrix, world[good]) - pixel[good]) ** 2).sum(1))
    return matrix, (f"fitted to {good.sum()} of {len(good)} annotation.vsp pixel/obsmat pairs, "
                    f"RMS residual {np.sqrt((resid ** 2).mean()):.2f} px")


def positive_w(matrix: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``matrix`` scaled so that w > 0 on the data and w = 1 on average (same pixels)."""
    w = np.c_[xy, np.ones(len(xy))] @ matrix[2]
    if not (np.all(w > 0) or np.all(w < 0)):
        raise SystemExit("the homography puts some points behind the image plane (w changes sign)")
    return matrix / w.mean()


def segment_hits(colrow: np.ndarray, ids: np.ndarray, mask: np.ndarray) -> tuple[int, int, int, int]:
    """How many track segments (consecutive positions of one id, both inside the image) touch an
    obstacle pixel, sampled every half pixel along the segment, of how many; and how many tracks have
    such a segment, of how many."""
    height, width = mask.shape
    hits = total = 0
    hit_tracks: set = set()
    for a in range(len(colrow) - 1):
        if ids[a] != ids[a + 1]:
            continue
        p, q = colrow[a], colrow[a + 1]
        if not (inside_image(p[None], (height, width))[0] and inside_image(q[None], (height, width))[0]):
            continue
        total += 1
        steps = max(2, int(math.ceil(2 * np.abs(q - p).max())) + 1)
        line = p[None] + np.linspace(0, 1, steps)[:, None] * (q - p)[None]
        c, r = np.floor(line[:, 0]).astype(int), np.floor(line[:, 1]).astype(int)
        if mask[r, c].any():
            hits += 1
            hit_tracks.add(ids[a])
    return hits, total, len(hit_tracks), len(np.unique(ids))


def inside_image(colrow: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    height, width = shape
    return (colrow[:, 0] >= 0) & (colrow[:, 0] < width) & (colrow[:, 1] >= 0) & (colrow[:, 1] < height)


def check_orders(raw: Path, name: str, obs: np.ndarray, shape: tuple[int, int], mask: np.ndarray | None) -> dict:
    """The empirical check of a shipped H's pixel order: both orders, fraction inside, obstacle hits."""
    h = np.loadtxt(raw / name)
    out = {}
    for order in ("rowcol", "colrow"):
        colrow = project(from_shipped(h, order), obs[:, 2:4])
        inside = inside_image(colrow, shape)
        entry = {"inside": float(inside.mean())}
        if mask is not None:
            hits, total, tracks_hit, tracks = segment_hits(colrow, obs[:, 1], mask)
            entry["segments_on_obstacles"] = hits / max(total, 1)
            entry["tracks_crossing_obstacles"] = tracks_hit / max(tracks, 1)
        out[order] = entry
    return out


# --- writing ------------------------------------------------------------------------------------------

def pool(pixels: np.ndarray, cell: int) -> np.ndarray:
    """[ceil(H/k), ceil(W/k), C]: the mean per band of each k x k block (edge blocks: of the pixels held)."""
    h, w, c = pixels.shape
    rows, cols = -(-h // cell), -(-w // cell)
    padded = np.zeros((rows * cell, cols * cell, c))
    padded[:h, :w] = pixels
    sums = padded.reshape(rows, cell, cols, cell, c).sum(axis=(1, 3))
    held = np.minimum(cell, h - cell * np.arange(rows))[:, None] * np.minimum(cell, w - cell * np.arange(cols))[None, :]
    return sums / held[:, :, None]


def write_split(directory: Path, scene: str, features: np.ndarray, channels: list[str], matrix: np.ndarray,
                cell: int, tracks: list[tuple[int, np.ndarray, np.ndarray]], cells_mode: bool) -> int:
    """One own-data directory; returns the number of lines written to paths.csv."""
    (directory / "maps").mkdir(parents=True, exist_ok=True)
    transform = directory / "maps" / f"{scene}.transform.json"
    if cells_mode:
        np.save(directory / "maps" / f"{scene}.npy", pool(features, cell).astype(np.float32))
        if transform.exists():
            transform.unlink()
    else:
        np.save(directory / "maps" / f"{scene}.npy", features.astype(np.float32))
        transform.write_text(json.dumps({"world_to_pixel": matrix.tolist(), "cell": cell}, indent=1) + "\n")
    (directory / "channels.txt").write_text("\n".join(channels) + "\n")
    lines = 0
    with open(directory / "paths.csv", "w", newline="") as handle:
        out = csv.writer(handle)
        out.writerow(["path", "map", "row", "col"] if cells_mode else ["path", "map", "x", "y", "t"])
        for ped, rows, grid in tracks:
            name = f"{scene}_{ped}"
            for (frame, _, x, y), (r, c) in zip(rows, grid):
                out.writerow([name, scene, int(r), int(c)] if cells_mode else [name, scene, repr(float(x)), repr(float(y)), int(frame)])
                lines += 1
    return lines


def draw(path: Path, image: np.ndarray, mask: np.ndarray | None, splits: dict, scene: str, note: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    height, width = image.shape[:2]
    fig, ax = plt.subplots(figsize=(width / 60, height / 60 + 0.6))
    ax.imshow(image, extent=(0, width, height, 0))
    if mask is not None and mask.any():
        ax.contour(np.arange(width) + 0.5, np.arange(height) + 0.5, mask, [0.5], colors="yellow", linewidths=0.8)
    colours = {"train": "tab:red", "val": "tab:orange", "test": "tab:blue"}
    for split, tracks in splits.items():
        for k, (_, _, colrow) in enumerate(tracks):
            ax.plot(colrow[:, 0], colrow[:, 1], "-", color=colours[split], lw=0.6, alpha=0.8,
                    label=f"{split} ({len(tracks)})" if k == 0 else None)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title(f"{scene}: {note}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


# --- main ---------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--raw", type=Path, required=True, help="folder with obsmat.txt, H.txt, reference.png [, map.png]")
    parser.add_argument("--scene", required=True, help="scene name: the map's name and the path ids' prefix "
                        f"(known presets: {', '.join(sorted(PRESETS))})")
    parser.add_argument("--out", type=Path, required=True, help="writes OUT/train, OUT/val, OUT/test")
    parser.add_argument("--cell", type=int, default=8, help="pixels per grid cell side (default 8)")
    parser.add_argument("--split", type=float, nargs=2, default=(0.6, 0.15), metavar=("TRAIN", "VAL"),
                        help="fractions of the pedestrians (by first frame) for train and val; test gets the rest "
                             "(default 0.6 0.15)")
    parser.add_argument("--homography", default=None,
                        help="image->world file in --raw (e.g. H.txt, H-old.txt) or 'vsp' (fit to annotation.vsp); "
                             "default: the scene's preset, else H.txt")
    parser.add_argument("--order", choices=("rowcol", "colrow", "auto"), default=None,
                        help="what inv(H) gives: (row, col) or (col, row); auto picks the better of the printed "
                             "check (default: the preset, else auto)")
    parser.add_argument("--image", default="reference.png", help="the image in --raw giving the RGB channels "
                        "(default reference.png)")
    parser.add_argument("--mask", default="map.png", help="obstacle mask in --raw, used when present (default map.png; "
                        "'none' for none)")
    parser.add_argument("--cells", action="store_true", help="write path,map,row,col and a pooled map instead of "
                        "world coordinates and a transform file")
    parser.add_argument("--picture", type=Path, default=None, help="draw all kept tracks on the image to this PNG")
    args = parser.parse_args(argv)
    if args.cell < 1:
        parser.error("--cell must be >= 1")
    train_fraction, val_fraction = args.split
    if not (0 < train_fraction and 0 <= val_fraction and train_fraction + val_fraction < 1):
        parser.error("--split TRAIN VAL needs 0 < TRAIN, 0 <= VAL and TRAIN + VAL < 1")

    raw, scene = args.raw, args.scene
    preset = PRESETS.get(scene) or PRESETS.get(raw.name) or {}
    obs = read_obsmat(raw / "obsmat.txt")
    image = read_image(raw / args.image)
    shape = image.shape[:2]
    mask = None
    if args.mask != "none" and (raw / args.mask).exists():
        mask = read_mask(raw / args.mask, shape)
    print(f"{scene}: {raw / 'obsmat.txt'}: {len(obs)} positions of {len(np.unique(obs[:, 1]))} pedestrians, "
          f"frames {int(obs[:, 0].min())}-{int(obs[:, 0].max())}; image {shape[1]}x{shape[0]} px"
          f"{'; obstacle mask ' + args.mask if mask is not None else '; no obstacle mask'}")

    source = args.homography or preset.get("homography", "H.txt")
    if source == "vsp":
        matrix, note = fit_vsp(raw, obs, shape)
        for name in ("H.txt", "H-old.txt"):  # how far the shipped matrices are from the annotation's pixels
            if (raw / name).exists():
                shipped = project(from_shipped(np.loadtxt(raw / name), "rowcol"), obs[:, 2:4])
                offset = np.median(shipped - project(matrix, obs[:, 2:4]), axis=0)
                print(f"  check: inv({name}) as (row, col) is off the annotation by median (col {offset[0]:+.1f}, "
                      f"row {offset[1]:+.1f}) px")
        note = f"world_to_pixel {note}"
    else:
        checks = check_orders(raw, source, obs, shape, mask)
        for order, entry in checks.items():
            text = ", ".join(f"{k.replace('_', ' ')} {v:.1%}" for k, v in entry.items())
            print(f"  check: inv({source}) read as ({'row, col' if order == 'rowcol' else 'col, row'}): {text}")
        order = args.order or preset.get("order", "auto")

        def score(entry):
            return entry["inside"] - entry.get("tracks_crossing_obstacles", 0.0)

        best = max(checks, key=lambda o: score(checks[o]))
        if order == "auto":
            order = best
        elif order != best:
            print(f"  warning: the check favours {best}, using {order} as asked", file=sys.stderr)
        matrix = from_shipped(np.loadtxt(raw / source), order)
        vsp = raw / "annotation.vsp"
        if vsp.exists():
            world, pixel = vsp_pairs(read_vsp(vsp), obs, shape)
            err = project(matrix, world) - pixel
            print(f"  check: against annotation.vsp pixels (W/2 + x, H/2 - y): median offset (col {np.median(err[:, 0]):+.1f}, "
                  f"row {np.median(err[:, 1]):+.1f}) px, median distance {np.median(np.hypot(*err.T)):.1f} px")
        note = f"world_to_pixel = inv({source}) read as {'(row, col)' if order == 'rowcol' else '(col, row)'}"
    matrix = positive_w(matrix, obs[:, 2:4])
    print(f"  using {note}")

    colrow = project(matrix, obs[:, 2:4])
    inside = inside_image(colrow, shape)
    pixel_rc = np.floor(colrow[:, ::-1]).astype(int)  # (row, col)
    grid = pixel_rc // args.cell
    grid_shape = (-(-shape[0] // args.cell), -(-shape[1] // args.cell))
    print(f"  dropped {int((~inside).sum())} of {len(obs)} positions outside the image")

    people = []  # (first frame, id, rows, grid cells, colrow)
    dropped_people = 0
    for ped in np.unique(obs[:, 1]):
        sel = (obs[:, 1] == ped) & inside
        if not sel.any() or len({tuple(g) for g in grid[sel]}) < 2:
            dropped_people += 1
            continue
        people.append((obs[sel][0, 0], int(ped), obs[sel], grid[sel], colrow[sel]))
    print(f"  dropped {dropped_people} pedestrians seen in fewer than 2 distinct cells of {args.cell} px "
          f"(or never inside the image)")
    people.sort(key=lambda p: (p[0], p[1]))
    n = len(people)
    n_train = int(round(train_fraction * n))
    n_val = int(round(val_fraction * n))
    parts = {"train": people[:n_train], "val": people[n_train:n_train + n_val], "test": people[n_train + n_val:]}

    channels = ["red", "green", "blue"]
    features = image
    if mask is not None:
        channels.append("obstacle")
        features = np.concatenate([image, mask[:, :, None]], axis=2)
    on_obstacle = 0
    if mask is not None:
        kept = np.vstack([p[4] for p in people])
        on_obstacle = int(mask[np.floor(kept[:, 1]).astype(int), np.floor(kept[:, 0]).astype(int)].sum())
    for split, members in parts.items():
        tracks = [(ped, rows, g) for _, ped, rows, g, _ in members]
        lines = write_split(args.out / split, scene, features, channels, matrix, args.cell, tracks, args.cells)
        frames = (int(members[0][0]), int(max(p[2][-1, 0] for p in members))) if members else (0, 0)
        print(f"  {split}: {len(members)} pedestrians, {lines} positions, frames {frames[0]}-{frames[1]} -> "
              f"{args.out / split}")
    print(f"  map {shape[0]}x{shape[1]} px, {len(channels)} channels ({', '.join(channels)}); grid "
          f"{grid_shape[0]}x{grid_shape[1]} cells of {args.cell} px"
          + (f"; {on_obstacle} kept positions on obstacle pixels" if mask is not None else ""))
    if args.picture is not None:
        draw(args.picture, image, mask, {k: [(p[1], p[2], p[4]) for p in v] for k, v in parts.items()}, scene, note)
        print(f"  picture -> {args.picture}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
