"""The paper's experiments as lists of independent cells.

A :class:`Cell` is one fit: one method on one world (benchmark, world options, run) with one feature
kind and N demonstrations, scored on its training world and the run's transfer worlds (SPEC §2.6).
Its :attr:`Cell.id` names its result file, so a cell is computed once per output directory however
many presets list it (the reconstructions reuse the demonstration sweeps' N = 64 / N = 128 cells).

A :class:`Preset` lists the cells of one experiment under a :class:`Profile` — the protocol's runs,
N values and colour counts. ``FULL`` is SPEC §2.6 exactly; ``QUICK`` is a first look whose every
change is listed in :attr:`Profile.changes` and printed in the report.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax

from ..benchmarks import get_benchmark, world_config
from ...errors import InputError
from ...methods import get_method, registered
from ..protocol import run_seed

__all__ = ["Cell", "Profile", "Preset", "FULL", "QUICK", "PROFILES", "PRESETS", "get_preset", "preset_cells", "applicable"]

#: Feature kinds made of binary indicators, what a method whose registry entry has
#: ``binary_features`` takes (NPB-FIRL builds logical conjunctions of binary atomic features,
#: SPEC §8.1, and the toolkit runs FIRL only with discrete features, SPEC §2.3).
BINARY_FEATURES = {("objectworld", "discrete"), ("binaryworld", "neighbourhood")}

Option = tuple[str, Any]
ConfigOption = tuple[str, str, Any]


def _hashable(value: Any) -> Any:
    """Lists become tuples, so options stay hashable and compare equal after a JSON round trip."""
    return tuple(_hashable(v) for v in value) if isinstance(value, (list, tuple)) else value


def _listed(value: Any) -> Any:
    """Tuples as lists, as JSON gives them back: a cell's dict equals its stored record's."""
    return [_listed(v) for v in value] if isinstance(value, (list, tuple)) else value


def digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


@functools.cache
def feature_kinds(env: str) -> tuple[str, ...]:
    """The feature kinds of a registered benchmark (the registry knows configs, its worlds know kinds)."""
    entry = get_benchmark(env)
    return type(entry.build(entry.config_type(), key=jax.random.key(0))).feature_kinds


def applicable(method: str, env: str, features: str) -> bool:
    """Whether ``method`` runs on this benchmark's feature kind (NPB-FIRL: binary kinds only)."""
    return not get_method(method).binary_features or (env, features) in BINARY_FEATURES


@dataclass(frozen=True)
class Cell:
    """One independent job of a sweep; everything it computes follows from these fields.

    * ``method`` — a registered method (:func:`deepirl.methods.registered`).
    * ``env`` / ``features`` — a registered benchmark and one of its feature kinds.
    * ``demos`` — N, the number of expert demonstrations (length 8, SPEC §2.5).
    * ``run`` — 1, 2, …: the world seed is ``run − 1`` and the transfer seeds ``1000·run + t`` (SPEC §2.6).
    * ``world`` — benchmark config overrides, e.g. ``(("colours", 4),)``; values equal to the
      benchmark's default are dropped, so equal worlds give equal ids.
    * ``options`` — ``(config name, field, value)`` replacements of the method's default configs
      (:func:`deepirl.paper.recommended.study_configs`), e.g. ``("model", "kind", "conv")``.
    """

    method: str
    env: str
    features: str
    demos: int
    run: int
    world: tuple[Option, ...] = ()
    options: tuple[ConfigOption, ...] = ()

    def __post_init__(self) -> None:
        if self.method not in registered():
            raise InputError(f"unknown method {self.method!r}; methods: {', '.join(registered())}")
        entry = get_benchmark(self.env)  # names the registered benchmarks when unknown
        kinds = feature_kinds(self.env)
        if self.features not in kinds:
            raise InputError(f"{self.env} has no feature kind {self.features!r}; kinds: {', '.join(kinds)}")
        if isinstance(self.demos, bool) or not isinstance(self.demos, int) or self.demos < 1:
            raise InputError(f"demos must be a positive integer, got {self.demos!r}")
        run_seed(self.run)  # a positive integer
        defaults = dataclasses.asdict(entry.config_type())
        world = tuple(sorted((str(k), _hashable(v)) for k, v in self.world if defaults.get(k, object()) != v))
        world_config(self.env, **dict(world))  # unknown or invalid options fail here, naming the option
        object.__setattr__(self, "world", world)
        object.__setattr__(self, "options", tuple(sorted((str(c), str(f), _hashable(v)) for c, f, v in self.options)))
        if not applicable(self.method, self.env, self.features):
            raise InputError(f"{self.method} needs binary features; {self.env} {self.features!r} features are not")

    @property
    def seed(self) -> int:
        """The training world's seed, which also seeds the demonstrations and the method."""
        return run_seed(self.run)

    def world_config(self) -> Any:
        return world_config(self.env, **dict(self.world))

    @property
    def id(self) -> str:
        """A stable, file-name-safe name: the readable fields, then a digest of any config options."""
        world = "".join(f"-{k}{_compact(v)}" for k, v in self.world)
        name = f"{self.method}_{self.env}{world}_{self.features}_N{self.demos}_run{self.run}"
        if self.options:
            name += "_" + digest(_listed(self.options))[:10]
        return name

    @property
    def model_kind(self) -> str:
        """The reward network the cell trains, as its method's registry entry names it from the options
        (DeepIRL: ``mlp`` unless an option says otherwise); "" for the baselines."""
        return get_method(self.method).network(self.options)

    def as_dict(self) -> dict[str, Any]:
        return {
            "method": self.method, "env": self.env, "features": self.features, "demos": self.demos,
            "run": self.run, "world": _listed(self.world), "options": _listed(self.options),
        }

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> Cell:
        return cls(
            record["method"], record["env"], record["features"], record["demos"], record["run"],
            tuple(tuple(o) for o in record["world"]), tuple(tuple(o) for o in record["options"]),
        )


def _compact(value: Any) -> str:
    text = "x".join(map(str, value)) if isinstance(value, tuple) else str(value)
    return re.sub(r"[^A-Za-z0-9.]+", "", text)


@dataclass(frozen=True)
class Profile:
    """The protocol a preset's cells follow: runs, N values, distractor colour counts, and changes.

    ``world`` and ``options`` are added to every cell (a smaller world, fewer iterations …) and must
    be listed in ``changes``, which the report prints: a profile never changes the protocol silently.
    ``options`` maps a method name to its ``(config, field, value)`` replacements.
    """

    name: str
    runs: int
    demos: tuple[int, ...]
    colours: tuple[int, ...]
    reconstruction_run: int = 1
    world: tuple[Option, ...] = ()
    options: tuple[tuple[str, tuple[ConfigOption, ...]], ...] = ()
    changes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.runs < 1 or not self.demos or not self.colours:
            raise InputError(f"profile {self.name!r} needs at least one run, one N and one colour count")
        if (self.world or self.options) and not self.changes:
            raise InputError(f"profile {self.name!r} changes worlds or configs: say how in `changes`")

    def method_options(self, method: str) -> tuple[ConfigOption, ...]:
        return dict(self.options).get(method, ())

    def as_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


#: SPEC §2.5–2.6: 8 runs on world seeds 0–7, N ∈ {4, …, 128}; the colour sweep C ∈ {2, …, 12} at N = 32.
FULL = Profile("full", runs=8, demos=(4, 8, 16, 32, 64, 128), colours=(2, 4, 6, 8, 10, 12))
#: A first look in minutes on two cores: the full protocol's settings on fewer runs, N and colours.
QUICK = Profile(
    "quick",
    runs=2,
    demos=(8, 32),
    colours=(2, 8),
    world=(("size", 16),),
    # GPIRL's random starts and NPB-FIRL's MCMC sweeps were 66 % and 20 % of the time at full settings.
    options=(
        ("gpirl", (("gpirl", "initialisations", 1), ("gpirl", "restarts", 0))),
        ("npbfirl", (("npbfirl", "max_iterations", 100),)),
    ),
    changes=(
        "2 runs (world seeds 0–1) instead of 8; standard errors over 2 runs are rough",
        "N ∈ {8, 32} instead of {4, 8, 16, 32, 64, 128}; the reconstructions use N = 32",
        "distractors: C ∈ {2, 8} instead of {2, 4, 6, 8, 10, 12}",
        "16×16 worlds instead of 32×32 (Objectworld and Binaryworld)",
        "GPIRL: 1 random start and no restarts instead of the toolkit's 5 starts and 1 (ARD) or 4 (warped) restarts",
        "NPB-FIRL: 100 MCMC sweeps (50 burn-in) instead of 300 (150 burn-in)",
        "DeepIRL and MaxEnt: unchanged (the full profile's settings)",
    ),
)
PROFILES = {profile.name: profile for profile in (FULL, QUICK)}

# --- the experiments --------------------------------------------------------------------------------

#: The paper's comparison, in its legend order; NPB-FIRL only where the features are binary.
#: The comparisons add every other registered method after these (:func:`compared`).
COMPARED = ("deepirl", "gpirl", "maxent", "npbfirl")
#: (benchmark, feature kind) of the demonstration sweeps: Figure 5 a–d and Figure 6.
OBJECTWORLD_KINDS = ("continuous", "discrete")
BINARYWORLD_KINDS = ("neighbourhood",)
#: The paper's spatial network (§4.3): five layers, 3×3 convolutions in the first two (widths: ours);
#: the rest of its settings are study_configs("deepirl", "raw", N)'s (the outside read as empty cells,
#: kernels tied to the grid's symmetries).
CONV_OPTIONS = (("model", "kind", "conv"), ("model", "hidden", (32, 32, 32, 32)))
#: 3×3 layers of the spatial network per benchmark, chosen by the held-out log-likelihood of the
#: protocol's demonstrations (docs/results/deepirl-measurements.md, "Measured: selection, input
#: relevance, border and symmetry"): Binaryworld's reward reads the 3×3 neighbourhood,
#: Objectworld's distances up to 3 cells.
CONV_SPATIAL_LAYERS = {"objectworld": 2, "binaryworld": 1}


def conv_options(env: str) -> tuple[tuple[str, str, Any], ...]:
    """The options of the spatial experiment's convolutional cells on ``env``."""
    layers = CONV_SPATIAL_LAYERS[env]
    return CONV_OPTIONS + ((("model", "spatial_layers", layers),) if layers != 2 else ())
#: Spatial experiment: (benchmark, designed kind, raw kind).
SPATIAL = (("objectworld", "continuous", "raw"), ("binaryworld", "neighbourhood", "raw"))


@dataclass(frozen=True)
class Preset:
    """A named experiment: ``cells(profile)`` lists its cells; ``figure`` names its paper figure."""

    name: str
    title: str
    figure: str
    build: Callable[[Profile], list[Cell]]

    def cells(self, profile: Profile, methods: tuple[str, ...] | None = None) -> list[Cell]:
        """The preset's unique cells in order; with ``methods``, only those methods' cells."""
        cells = list(dict.fromkeys(self.build(profile)))
        return cells if methods is None else [cell for cell in cells if cell.method in check_methods(methods)]


def _available(methods: tuple[str, ...]) -> tuple[str, ...]:
    """``methods`` less those this installation's registry lacks (with a warning naming them)."""
    known = registered()
    missing = [m for m in methods if m not in known]
    if missing:
        warnings.warn(
            f"{', '.join(missing)} not in deepirl.methods.registered() ({', '.join(known)}); its cells are left out",
            stacklevel=3,
        )
    return tuple(m for m in methods if m in known)


def compared() -> tuple[str, ...]:
    """The comparisons' methods: :data:`COMPARED`, then every other registered method."""
    return _available(COMPARED) + tuple(m for m in registered() if m not in COMPARED)


def _cell(profile: Profile, method: str, env: str, kind: str, demos: int, run: int, *,
          world: tuple[Option, ...] = (), options: tuple[ConfigOption, ...] = ()) -> Cell:
    return Cell(method, env, kind, demos, run, world=profile.world + world, options=profile.method_options(method) + options)


def _demo_sweep(env: str, kinds: tuple[str, ...]) -> Callable[[Profile], list[Cell]]:
    def build(profile: Profile) -> list[Cell]:
        return [
            _cell(profile, method, env, kind, n, run)
            for kind in kinds
            for method in compared()
            if applicable(method, env, kind)
            for n in profile.demos
            for run in range(1, profile.runs + 1)
        ]

    return build


def _reconstruction_demos(profile: Profile, paper_demos: int) -> int:
    """The paper's N when the profile has it, else the profile's largest N."""
    return paper_demos if paper_demos in profile.demos else max(profile.demos)


def _reconstructions(profile: Profile) -> list[Cell]:
    # Figure 4: Objectworld, continuous, N = 64; Figure 7: Binaryworld, N = 128 (one run each).
    settings = (("objectworld", "continuous", 64), ("binaryworld", "neighbourhood", 128))
    return [
        _cell(profile, method, env, kind, _reconstruction_demos(profile, n), profile.reconstruction_run)
        for env, kind, n in settings
        for method in compared()
        if applicable(method, env, kind)
    ]


def _spatial(profile: Profile) -> list[Cell]:
    # Figure 8: the convolutional network on raw inputs against the per-state MLP on designed features.
    return [
        _cell(profile, "deepirl", env, kind, n, run, options=options)
        for env, designed, raw in SPATIAL
        for kind, options in ((designed, ()), (raw, conv_options(env)))
        for n in profile.demos
        for run in range(1, profile.runs + 1)
    ]


#: N of the colour sweep ([GP11] Fig. 2, SPEC §2.5).
DISTRACTOR_DEMOS = 32


def _distractors(profile: Profile) -> list[Cell]:
    return [
        # DeepIRL's warp follows the 2C features' depth by itself (study_configs).
        _cell(profile, method, "objectworld", kind, DISTRACTOR_DEMOS, run, world=(("colours", c),))
        for kind in OBJECTWORLD_KINDS
        for method in compared()
        if applicable(method, "objectworld", kind)
        for c in profile.colours
        for run in range(1, profile.runs + 1)
    ]


PRESETS: dict[str, Preset] = {
    preset.name: preset
    for preset in (
        Preset("objectworld-demos", "Objectworld: EVD against N", "Figure 5 (a–d)", _demo_sweep("objectworld", OBJECTWORLD_KINDS)),
        Preset("binaryworld-demos", "Binaryworld: EVD against N", "Figure 6", _demo_sweep("binaryworld", BINARYWORLD_KINDS)),
        Preset("reconstructions", "Learned rewards beside the ground truth", "Figures 4 and 7", _reconstructions),
        Preset("spatial", "Convolutional network on raw inputs against designed features", "Figure 8", _spatial),
        Preset("distractors", "Objectworld: EVD against the number of colours, N = 32", "[GP11] Figure 2", _distractors),
    )
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}, or all")
    return PRESETS[name]


def check_methods(methods: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    unknown = [m for m in methods if m not in registered()]
    if unknown:
        raise InputError(f"unknown method {unknown[0]!r}; methods: {', '.join(registered())}")
    return tuple(methods)


def preset_cells(names: list[str] | tuple[str, ...], profile: Profile, methods: tuple[str, ...] | None = None) -> list[Cell]:
    """The unique cells of the named presets, in order (a cell several presets share appears once);
    with ``methods``, only those methods' cells."""
    return list(dict.fromkeys(cell for name in names for cell in get_preset(name).cells(profile, methods)))
