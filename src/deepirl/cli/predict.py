"""``deepirl predict``: apply a saved model to a feature file.

``deepirl predict --model DIR/model --features F.npy|F.npz[:KEY] --out R.npy`` applies a saved model
to any feature array ``[H, W, D]`` or ``[S, D]`` (:func:`deepirl.saved.check_features` says which
are refused) and writes the reward ``[H, W]`` or ``[S]`` to exactly ``R.npy``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .files import load_array, replaced_note, save_array


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "predict",
        help="apply a saved model to a feature file",
        description=(
            "Apply a saved model to features ([H, W, D] or [S, D]) from F.npy, the only array of F.npz, or "
            "array KEY of F.npz:KEY; write the reward R.npy ([H, W] or [S]). Features must be finite real "
            "numbers of the model's depth D; integer or boolean features are converted to the model's float "
            "dtype, with a note on stderr."
        ),
    )
    parser.add_argument("--model", required=True, type=Path, help="a saved model directory (DIR/model of train)")
    parser.add_argument(
        "--features", required=True, metavar="F.npy|F.npz[:KEY]",
        help="a feature array [H, W, D] or [S, D]: an .npy file, an .npz with one array, or KEY of an .npz "
        "(e.g. DIR/world.npz:features_continuous)",
    )
    parser.add_argument("--out", required=True, type=Path, help="the .npy file to write (exactly this name)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..saved import load_model, predict

    model = load_model(args.model)
    reward = predict(model, load_array(args.features), name=args.features)
    replaced = save_array(args.out, reward)
    print(f"reward {tuple(reward.shape)} in [{reward.min():.4g}, {reward.max():.4g}] -> {args.out}{replaced_note(replaced)}")
    return 0
