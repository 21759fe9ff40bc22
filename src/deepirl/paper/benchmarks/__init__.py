"""Grid benchmarks — Objectworld (SPEC §2) and Binaryworld (SPEC §3) — and their registry.

>>> from deepirl.paper.benchmarks import make
>>> world = make("objectworld", seed=0, size=16)
>>> world.features("discrete").shape
(16, 16, 60)
"""

from .binaryworld import Binaryworld as Binaryworld
from .binaryworld import BinaryworldConfig as BinaryworldConfig
from .binaryworld import make_binaryworld as make_binaryworld
from .contract import ContractViolation as ContractViolation
from .contract import check_benchmark as check_benchmark
from .objectworld import Objectworld as Objectworld
from .objectworld import ObjectworldConfig as ObjectworldConfig
from .objectworld import make_objectworld as make_objectworld
from .registry import BenchmarkEntry as BenchmarkEntry
from .registry import build_world as build_world
from .registry import feature_depth as feature_depth
from .registry import get_benchmark as get_benchmark
from .registry import make as make
from .registry import register as register
from .registry import registered as registered
from .registry import world_config as world_config
from .world import GridWorld as GridWorld

register(
    "objectworld",
    ObjectworldConfig,
    make_objectworld,
    description="coloured objects; reward from distances to outer colours 1 and 2 (SPEC §2)",
)
register(
    "binaryworld",
    BinaryworldConfig,
    make_binaryworld,
    description="blue/red cells; reward from the blue count of the 3x3 neighbourhood (SPEC §3)",
)
