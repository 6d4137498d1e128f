"""``graspbench evaluate``: Top-k and physical scores of a checkpoint."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.options import (
    positive,
    positive_float,
)


def _evaluate(args: argparse.Namespace) -> int:
    from graspbench.learning.checkpoint import load_checkpoint
    from graspbench.learning.data import GraspDataset
    from graspbench.learning.evaluate import physical_scores, top_k

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    model, meta = load_checkpoint(args.model)
    val = GraspDataset(args.data, "val" if not args.all else "all", labels_per_image=None)
    if args.images is not None:
        val.indices = val.indices[: args.images]
    scores = top_k(model, meta["q_activation"], val)
    print(
        f"Top-1 {scores.top1:.3f}, Top-5 {scores.top5:.3f} over {scores.images} images; "
        f"at the labels: width error {scores.width_mae_px:.2f} px, "
        f"angle error {scores.angle_mae_deg:.1f} deg (mean absolute)"
    )
    if args.physical > 0:
        phys = physical_scores(
            model,
            meta["q_activation"],
            val,
            samples=args.samples,
            images=args.physical,
            width_scale=args.width_scale,
        )
        if phys.grasps:
            print(
                f"physical: accuracy {phys.accuracy:.3f}, recall {phys.recall:.3f}, precision "
                f"{phys.precision:.3f} over {phys.grasps} executed grasps on {phys.images} "
                f"images ({phys.successes} succeeded)"
            )
        best = round(phys.top1_success * phys.images)
        print(
            f"physical Top-1: the best grasp succeeded on {best}/{phys.images} images "
            f"({phys.top1_success:.3f})"
        )
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    evaluate = commands.add_parser(
        "evaluate", help="offline Top-1/Top-5 and physical accuracy/recall of a checkpoint"
    )
    evaluate.add_argument("--model", type=Path, required=True, help="checkpoint path")
    evaluate.add_argument("--data", type=Path, required=True, help="dataset folder")
    evaluate.add_argument(
        "--images", type=positive(1), help="use only the first N validation images"
    )
    evaluate.add_argument(
        "--all", action="store_true", help="evaluate on every image, not only the validation split"
    )
    evaluate.add_argument(
        "--physical",
        type=positive(0),
        default=100,
        help="images whose sampled grasps are executed (default: %(default)s; 0 skips)",
    )
    evaluate.add_argument(
        "--samples",
        type=positive(0),
        default=100,
        help="uniformly sampled grasps executed per image; 0 executes only the best grasp "
        "(default: 100)",
    )
    evaluate.add_argument("--threads", type=positive(1), help="torch CPU threads")
    evaluate.add_argument(
        "--width-scale",
        type=positive_float,
        default=1.0,
        help="physical scores: open this many times the predicted width (default: 1)",
    )
    evaluate.set_defaults(handler=_evaluate)
