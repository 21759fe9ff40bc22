"""A synthetic town for the navigation example: a map, its features and its known true cost.

Conventions (as in :mod:`deepirl.planning.goal.grid_moves`): a map is ``[H, W, C]``, a cell is
``(row, col)`` with row 0 the top row.

Layout of :func:`make_town`:

* **Roads** — full-length main roads in both directions with jittered spacing (the land between two
  neighbouring roads is ``min_block`` to ``max_block`` cells wide), so every map has at least one
  road each way and the main roads form one connected grid; some blocks are split by a **side
  street** that runs from road to road (or to the map edge), so it joins the grid too.
* **Pavement** — strips ``pavement_width`` cells wide beside every road.
* **Blocks** — what is left between the pavements. Each block is *built-up* (probability
  ``building_fraction``): cut into lots, each lot holding a rectangular **building** with a one-cell
  **grass** yard around it (so the yards join up and reach the pavement); a *park* (probability
  ``park_fraction``): **grass** with a few patches of **rough** ground; or otherwise *waste ground*:
  **rough** with a few grass patches.
* **Slope** — a smooth random field, the sum of ``slope_bumps`` Gaussian bumps of random centre,
  width and sign, normalised to ``[0, 1]``.

Every non-building cell is reachable from every other one under 4-connectivity (the yards ring every
building), and the road and pavement cells form one 4-connected network.

The cells' channels, terrains and **true cost** (a function of the cell's own features only) are
:mod:`deepirl.navigation.terrain`'s.
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from ..errors import InputError
from .terrain import BUILDING, GRASS, PAVEMENT, ROAD, ROUGH, SLOPE_CHANNEL, TERRAINS, TOWN_CHANNELS, true_cost

__all__ = ["TownConfig", "Town", "make_town", "sample_endpoints", "terrain_fractions"]

@dataclasses.dataclass(frozen=True)
class TownConfig:
    """The settings of :func:`make_town`; checked on creation (an :class:`~deepirl.InputError` names the field).

    Attributes:
        height, width: map size in cells (at least 8 each).
        min_block, max_block: range of the land width between two neighbouring parallel main roads
            (pavement included), drawn anew for each gap; the jitter of the street grid.
        road_width: width of every road, in cells.
        pavement_width: width of the pavement strip on each side of a road.
        side_street_prob: probability that a block (wide enough) is split by a side street.
        building_fraction: probability that a block is built-up (buildings in yards).
        park_fraction: probability that a block is a park (grass with rough patches); the rest
            (``1 - building_fraction - park_fraction``) is rough waste ground.
        min_lot, max_lot: a built-up block is cut into lots whose sides are ``min_lot`` to
            ``max_lot`` cells; a lot's building is the lot less a one-cell yard all round.
        building_prob: probability that a lot holds a building (else it is all yard).
        patches: number of rough patches in a park (grass patches in waste ground).
        slope_bumps: number of Gaussian bumps summed into the slope field (0: flat, slope 0).
    """

    height: int = 64
    width: int = 64
    min_block: int = 12
    max_block: int = 20
    road_width: int = 2
    pavement_width: int = 1
    side_street_prob: float = 0.35
    building_fraction: float = 0.6
    park_fraction: float = 0.25
    min_lot: int = 4
    max_lot: int = 8
    building_prob: float = 0.85
    patches: int = 2
    slope_bumps: int = 4

    def __post_init__(self) -> None:
        for name in ("height", "width", "min_block", "max_block", "road_width", "pavement_width", "min_lot", "max_lot"):
            _check_int(self, name, minimum=1)
        for name in ("patches", "slope_bumps"):
            _check_int(self, name, minimum=0)
        for name in ("side_street_prob", "building_fraction", "park_fraction", "building_prob"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 <= float(value) <= 1.0:
                raise InputError(f"TownConfig.{name} must be a fraction in [0, 1], got {value!r}")
        for name in ("height", "width"):
            if getattr(self, name) < 8:
                raise InputError(f"TownConfig.{name} must be at least 8 cells, got {getattr(self, name)}")
        if self.road_width >= min(self.height, self.width) // 2:
            raise InputError(
                f"TownConfig.road_width must be less than half the map's smaller side "
                f"({min(self.height, self.width)}), got {self.road_width}"
            )
        if self.min_block > self.max_block:
            raise InputError(f"TownConfig.min_block ({self.min_block}) must not exceed max_block ({self.max_block})")
        if self.min_block < 2 * self.pavement_width + 1:
            raise InputError(
                f"TownConfig.min_block must leave land between the pavements (at least "
                f"2 * pavement_width + 1 = {2 * self.pavement_width + 1}), got {self.min_block}"
            )
        if self.min_lot < 3:
            raise InputError(f"TownConfig.min_lot must be at least 3 (a building and its yard), got {self.min_lot}")
        if self.max_lot < 2 * self.min_lot - 1:
            raise InputError(
                f"TownConfig.max_lot must be at least 2 * min_lot - 1 = {2 * self.min_lot - 1} "
                f"(so a lot too big can be cut in two), got {self.max_lot}"
            )
        if float(self.building_fraction) + float(self.park_fraction) > 1.0:
            raise InputError(
                f"TownConfig.building_fraction + park_fraction must not exceed 1, got "
                f"{self.building_fraction} + {self.park_fraction}"
            )


def _check_int(config: TownConfig, name: str, *, minimum: int) -> None:
    value = getattr(config, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        kind = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise InputError(f"TownConfig.{name} must be {kind}, got {value!r}")


@dataclasses.dataclass(frozen=True, eq=False)
class Town:
    """A generated town; its arrays are read-only.

    Attributes:
        features: ``float32 [H, W, 6]`` — the :data:`TOWN_CHANNELS`.
        terrain: ``int32 [H, W]`` — index into :data:`TERRAINS` (0..4).
        cost: ``float64 [H, W]`` — the true cost, ``true_cost(features)``; > 0 everywhere.
        passable: ``bool [H, W]`` — not a building.
        config: the :class:`TownConfig` it was made with.
        seed: the seed it was made with.
    """

    features: np.ndarray
    terrain: np.ndarray
    cost: np.ndarray
    passable: np.ndarray
    config: TownConfig
    seed: int

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self.terrain.shape  # type: ignore[return-value]


def _check_seed(seed, what: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or int(seed) < 0:
        raise InputError(f"{what} must be a non-negative integer, got {seed!r}")
    return int(seed)


def _road_starts(n: int, config: TownConfig, rng: np.random.Generator) -> list[int]:
    """First index of each main road across an axis of length ``n``, with jittered gaps."""
    width = config.road_width
    starts = []
    s = int(rng.integers(config.min_block // 2, config.max_block + 1))  # land before the first road
    while s + width <= n:
        starts.append(s)
        s += width + int(rng.integers(config.min_block, config.max_block + 1))
    if not starts:
        starts = [(n - width) // 2]
    return starts


def _intervals(n: int, starts: list[int], width: int) -> list[tuple[int, int]]:
    """The ``[lo, hi)`` stretches of land between (and outside) the roads starting at ``starts``."""
    out, lo = [], 0
    for s in starts:
        if s > lo:
            out.append((lo, s))
        lo = s + width
    if lo < n:
        out.append((lo, n))
    return out


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Cells within Chebyshev distance ``radius`` of a ``True`` cell."""
    h, w = mask.shape
    padded = np.pad(mask, radius)
    out = np.zeros_like(mask)
    for dr in range(2 * radius + 1):
        for dc in range(2 * radius + 1):
            out |= padded[dr : dr + h, dc : dc + w]
    return out


def _split_lots(r0, r1, c0, c1, config: TownConfig, rng: np.random.Generator, out: list) -> None:
    """Cut ``[r0, r1) x [c0, c1)`` into lots with sides at most ``max_lot`` (and at least ``min_lot`` where cut)."""
    h, w = r1 - r0, c1 - c0
    if max(h, w) <= config.max_lot:
        out.append((r0, r1, c0, c1))
        return
    if h >= w:
        cut = r0 + int(rng.integers(config.min_lot, h - config.min_lot + 1))
        _split_lots(r0, cut, c0, c1, config, rng, out)
        _split_lots(cut, r1, c0, c1, config, rng, out)
    else:
        cut = c0 + int(rng.integers(config.min_lot, w - config.min_lot + 1))
        _split_lots(r0, r1, c0, cut, config, rng, out)
        _split_lots(r0, r1, cut, c1, config, rng, out)


def _patch(terrain, free, r0, r1, c0, c1, kind, rng) -> None:
    """Paint one random rectangle of ``kind`` inside ``[r0, r1) x [c0, c1)`` (on free cells only)."""
    h, w = r1 - r0, c1 - c0
    ph = int(rng.integers(1, max(2, h // 2) + 1))
    pw = int(rng.integers(1, max(2, w // 2) + 1))
    ph, pw = min(ph, h), min(pw, w)
    pr = r0 + int(rng.integers(0, h - ph + 1))
    pc = c0 + int(rng.integers(0, w - pw + 1))
    sub = free[pr : pr + ph, pc : pc + pw]
    terrain[pr : pr + ph, pc : pc + pw][sub] = kind


def _slope_field(h: int, w: int, bumps: int, rng: np.random.Generator) -> np.ndarray:
    """Sum of ``bumps`` random Gaussian bumps, normalised to ``[0, 1]`` (all zeros if flat)."""
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    field = np.zeros((h, w))
    size = float(max(h, w))
    for _ in range(bumps):
        cr, cc = rng.uniform(0, h), rng.uniform(0, w)
        sigma = rng.uniform(0.1, 0.35) * size
        amp = rng.uniform(0.5, 1.0) * rng.choice((-1.0, 1.0))
        field += amp * np.exp(-((rows - cr) ** 2 + (cols - cc) ** 2) / (2.0 * sigma**2))
    span = field.max() - field.min()
    if span <= 1e-12:
        return np.zeros((h, w))
    return (field - field.min()) / span


def make_town(config: TownConfig | None = None, seed: int = 0) -> Town:
    """A random town (see the module's docstring for the layout); the same ``seed`` gives the same town."""
    if config is None:
        config = TownConfig()
    if not isinstance(config, TownConfig):
        raise InputError(f"config must be a TownConfig, got {type(config).__name__}")
    seed = _check_seed(seed)
    rng = np.random.default_rng(seed)
    h, w, rw = config.height, config.width, config.road_width

    # Street grid: full-length main roads, then side streets splitting some blocks.
    road = np.zeros((h, w), bool)
    row_starts, col_starts = _road_starts(h, config, rng), _road_starts(w, config, rng)
    for s in row_starts:
        road[s : s + rw, :] = True
    for s in col_starts:
        road[:, s : s + rw] = True
    min_half = 2 * config.pavement_width + config.min_lot  # land each side of a side street
    blocks = []
    for r0, r1 in _intervals(h, row_starts, rw):
        for c0, c1 in _intervals(w, col_starts, rw):
            bh, bw = r1 - r0, c1 - c0
            if rng.random() < config.side_street_prob and max(bh, bw) >= 2 * min_half + rw:
                long = bh if bh > bw else bw
                cut = int(rng.integers(min_half, long - min_half - rw + 1))
                if bh > bw:  # a horizontal side street across the block's columns
                    road[r0 + cut : r0 + cut + rw, c0:c1] = True
                    blocks += [(r0, r0 + cut, c0, c1), (r0 + cut + rw, r1, c0, c1)]
                else:  # a vertical one across its rows
                    road[r0:r1, c0 + cut : c0 + cut + rw] = True
                    blocks += [(r0, r1, c0, c0 + cut), (r0, r1, c0 + cut + rw, c1)]
            else:
                blocks.append((r0, r1, c0, c1))
    pavement = _dilate(road, config.pavement_width) & ~road

    terrain = np.full((h, w), GRASS, dtype=np.int32)
    terrain[pavement] = PAVEMENT
    terrain[road] = ROAD
    free = ~(road | pavement)
    for r0, r1, c0, c1 in blocks:
        sub = free[r0:r1, c0:c1]
        if not sub.any():
            continue
        rr, cc = np.nonzero(sub)  # the block's interior: a rectangle inside its pavements
        ir0, ir1, ic0, ic1 = r0 + rr.min(), r0 + rr.max() + 1, c0 + cc.min(), c0 + cc.max() + 1
        u = rng.random()
        if u < config.building_fraction:
            lots: list = []
            _split_lots(ir0, ir1, ic0, ic1, config, rng, lots)
            for lr0, lr1, lc0, lc1 in lots:
                if lr1 - lr0 >= 3 and lc1 - lc0 >= 3 and rng.random() < config.building_prob:
                    inner = free[lr0 + 1 : lr1 - 1, lc0 + 1 : lc1 - 1]
                    terrain[lr0 + 1 : lr1 - 1, lc0 + 1 : lc1 - 1][inner] = BUILDING
        elif u < config.building_fraction + config.park_fraction:
            for _ in range(config.patches):
                _patch(terrain, free, ir0, ir1, ic0, ic1, ROUGH, rng)
        else:
            terrain[ir0:ir1, ic0:ic1][free[ir0:ir1, ic0:ic1]] = ROUGH
            for _ in range(config.patches):
                _patch(terrain, free, ir0, ir1, ic0, ic1, GRASS, rng)

    features = np.zeros((h, w, len(TOWN_CHANNELS)), dtype=np.float32)
    features[..., :SLOPE_CHANNEL] = np.eye(len(TERRAINS), dtype=np.float32)[terrain]
    features[..., SLOPE_CHANNEL] = _slope_field(h, w, config.slope_bumps, rng).astype(np.float32)
    cost = true_cost(features)
    passable = terrain != BUILDING
    for array in (features, terrain, cost, passable):
        array.setflags(write=False)
    return Town(features=features, terrain=terrain, cost=cost, passable=passable, config=config, seed=seed)


def sample_endpoints(
    town: Town, num: int, seed: int, *, min_distance: float | None = None
) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """``num`` random ``((r0, c0), (r1, c1))`` start-goal pairs on pavement or grass cells.

    Start and goal of a pair are at least ``min_distance`` apart (Euclidean, in cells; default
    ``max(H, W) / 3``), so distinct when ``min_distance > 0``. The same ``seed`` gives the same
    pairs. An :class:`~deepirl.InputError` if no pair that far apart can be found.
    """
    if not isinstance(town, Town):
        raise InputError(f"town must be a Town, got {type(town).__name__}")
    if isinstance(num, bool) or not isinstance(num, numbers.Integral) or int(num) < 0:
        raise InputError(f"num must be a non-negative integer, got {num!r}")
    seed = _check_seed(seed)
    h, w = town.shape
    if min_distance is None:
        min_distance = max(h, w) / 3.0
    if isinstance(min_distance, bool) or not isinstance(min_distance, numbers.Real) or not (
        0.0 <= float(min_distance) < np.inf
    ):
        raise InputError(f"min_distance must be a finite number >= 0, got {min_distance!r}")
    min_distance = float(min_distance)
    ok = ((town.terrain == PAVEMENT) | (town.terrain == GRASS)) & town.passable
    cells = np.argwhere(ok)
    if len(cells) < 2:
        raise InputError(f"the town has {len(cells)} pavement or grass cells: too few for a start and a goal")
    rng = np.random.default_rng(seed)
    pairs = []
    max_tries = 200
    for i in range(int(num)):
        for _ in range(max_tries):
            start = cells[rng.integers(len(cells))]
            dist = np.sqrt(((cells - start) ** 2).sum(axis=1))
            far = np.nonzero((dist >= min_distance) & (dist > 0))[0]
            if len(far):
                goal = cells[far[rng.integers(len(far))]]
                pairs.append(((int(start[0]), int(start[1])), (int(goal[0]), int(goal[1]))))
                break
        else:
            raise InputError(
                f"no start and goal {min_distance:g} cells apart found for pair {i} after {max_tries} tries; "
                f"lower min_distance (the map is {h} x {w})"
            )
    return pairs


def terrain_fractions(town: Town) -> dict[str, float]:
    """The fraction of the town's cells of each terrain, by name."""
    counts = np.bincount(town.terrain.ravel(), minlength=len(TERRAINS))
    return {name: float(counts[k]) / town.terrain.size for k, name in enumerate(TERRAINS)}
