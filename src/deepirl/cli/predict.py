"""``deepirl predict``: apply a saved model to a feature file.

``deepirl predict --model DIR/model --features F.npy|F.npz[:KEY] --out R.npy`` applies a saved model
to any feature array ``[H, W, D]`` or ``[S, D]`` (:func:`deepirl.saved.check_features` says which
are refused) and writes the reward ``[H, W]`` or ``[S]`` to exactly ``R.npy``. ``deepirl predict
--model RUN/model --map FILE --out R.npy [--png R.png]`` applies a cost model of ``deepirl train
--data`` to a map file of the own-data format and writes the reward ``[H, W]`` (``= -cost``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .arguments import UsageError
from .files import load_array, replaced_note, save_array


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "predict",
        help="apply a cost model to your own map file (--map), or a saved model to a feature file",
        description=(
            "With --map FILE: apply a cost model of train --data to your own map (.npy, .npz, .png, .jpg, .tif); "
            "write its reward R.npy [H, W] (= -cost) and, with --png, a picture of the map and its cost. With "
            "--features: apply a saved model of a benchmark run to features ([H, W, D] or [S, D]) from F.npy, the "
            "only array of F.npz, or "
            "array KEY of F.npz:KEY; write the reward R.npy ([H, W] or [S]). Features must be finite real "
            "numbers of the model's depth D; integer or boolean features are converted to the model's float "
            "dtype, with a note on stderr."
        ),
    )
    parser.add_argument("--model", required=True, type=Path, help="a saved model directory (DIR/model of train)")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--features", metavar="F.npy|F.npz[:KEY]",
        help="a feature array [H, W, D] or [S, D]: an .npy file, an .npz with one array, or KEY of an .npz "
        "(e.g. DIR/world.npz:features_continuous)",
    )
    source.add_argument(
        "--map", type=Path, metavar="FILE",
        help="a map file of the own-data format (.npy, .npz, .png, .jpg, .tif) for a cost model of deepirl train --data",
    )
    parser.add_argument("--out", required=True, type=Path, help="the .npy file to write (exactly this name)")
    parser.add_argument("--png", type=Path, default=None, help="with --map: also draw the cost map to this picture")
    parser.add_argument("--cell", type=int, default=None, metavar="PIXELS",
                        help="with --map: pool its pixels into cells of PIXELS x PIXELS, as deepirl train --cell (default: "
                        "the map's NAME.transform.json cell, else 1)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..saved import predict
    from .cost_model import load_saved_model, predict_map

    if args.map is not None:
        return predict_map(args)
    if args.png is not None:
        raise UsageError("deepirl predict: --png applies to --map")
    if args.cell is not None:
        raise UsageError("deepirl predict: --cell applies to --map")
    model, _ = load_saved_model(args.model, cost_network=False, needed="--features needs a reward model: pass --map FILE")
    reward = predict(model, load_array(args.features), name=args.features)
    replaced = save_array(args.out, reward)
    print(f"reward {tuple(reward.shape)} in [{reward.min():.4g}, {reward.max():.4g}] -> {args.out}{replaced_note(replaced)}")
    return 0
