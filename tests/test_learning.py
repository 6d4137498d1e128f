"""Networks, losses, training, checkpoints, selection and the learned planners."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import torch

from graspbench.learning.checkpoint import forward_maps, load_checkpoint, save_checkpoint
from graspbench.learning.config import (
    CheckpointError,
    TrainArgs,
    TrainingError,
    state_path,
    stopped_by,
)
from graspbench.learning.data import GraspDataset
from graspbench.learning.evaluate import physical_scores, top_k
from graspbench.learning.losses import (
    LOSSES,
    Q_ACTIVATION,
    LossWeights,
    dense_targets,
    loss_function,
)
from graspbench.learning.models import (
    build_model,
    count_parameters,
    input_memory_format,
    preprocess,
    table_depth,
)
from graspbench.learning.train import ResumeError, train
from graspbench.planners import Observation, PlannerError, load_planner
from graspbench.planners.selection import GraspMaps, peak_pixels, select_grasps

SIDE = 16
LABELS = torch.tensor([[[4.0, 5.0, 0.3, 30.0], [10.0, 11.0, -1.2, 45.0], [0.0, 0.0, 0.0, 0.0]]])
MASK = torch.tensor([[True, True, False]])


def _maps(value: float = 0.0) -> dict[str, torch.Tensor]:
    return {
        name: torch.full((1, 1, SIDE, SIDE), value, requires_grad=True)
        for name in ("q", "cos", "sin", "width")
    }


def _meta(loss: str = "mlgsl", arch: str = "fcn") -> dict:
    return {"arch": arch, "sam": "none", "loss": loss, "q_activation": Q_ACTIVATION[loss]}


def test_ggcnn2_has_the_published_parameter_count():
    assert count_parameters(build_model("ggcnn2")) == 66_676


@pytest.mark.parametrize("sam", ["none", "down", "up", "all"])
def test_fcn_maps_have_the_input_size(sam):
    model = build_model("fcn", sam)
    out = model(torch.zeros(2, 1, 64, 48))
    assert set(out) == {"q", "cos", "sin", "width"}
    assert all(v.shape == (2, 1, 64, 48) for v in out.values())
    # The forward helper pads sides that are not multiples of 4 and crops back.
    assert forward_maps(model, torch.zeros(1, 1, 30, 30))["q"].shape == (1, 1, 30, 30)


def _bottleneck_contrast(model: torch.nn.Module) -> float:
    """Spatial spread of the features after the dilated layers for a 4 cm box on a table."""
    depth = torch.full((1, 1, 64, 64), 0.5)
    depth[..., 24:40, 20:44] = 0.46
    up = next(
        i
        for i, layer in enumerate(model.features)
        if isinstance(layer, torch.nn.ConvTranspose2d | torch.nn.UpsamplingBilinear2d)
    )
    with torch.no_grad():
        return float(model.features[:up](preprocess(depth)).std(dim=(2, 3)).mean())


@pytest.mark.parametrize("arch", ["fcn", "ggcnn2"])
def test_kaiming_init_is_seeded_and_carries_the_scene_to_the_heads(arch):
    torch.manual_seed(0)
    pytorch = build_model(arch, init="pytorch")
    torch.manual_seed(0)
    kaiming = build_model(arch, init="kaiming")
    torch.manual_seed(0)
    again = build_model(arch, init="kaiming")
    for a, b in zip(kaiming.state_dict().values(), again.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    first = kaiming.features[0]
    fan_in = first.weight[0].numel()
    assert float(first.weight.detach().std()) == pytest.approx(math.sqrt(2.0 / fan_in), rel=0.1)
    assert not first.bias.any()
    assert kaiming.heads.q.bias.any()  # the heads keep PyTorch's default
    # He's scale carries the box through the ReLU layers; the default leaves a few times less.
    assert _bottleneck_contrast(kaiming) > 3 * _bottleneck_contrast(pytorch)
    with pytest.raises(ValueError, match="valid are pytorch, kaiming"):
        build_model(arch, init="xavier")
    with pytest.raises(ValueError, match="unknown init"):
        TrainArgs(data=".", out="x.pt", init="xavier")


def test_preprocess_measures_height_above_the_table():
    depth = torch.full((1, 1, 8, 8), 0.5)
    depth[0, 0, 2, 2] = 0.4
    x = preprocess(depth)
    assert x[0, 0, 0, 0] == 0.0 and x[0, 0, 2, 2] == pytest.approx(0.5)


@pytest.mark.parametrize("loss", LOSSES)
def test_each_loss_is_finite_and_raises_q_at_a_label(loss):
    maps = _maps()
    value = loss_function(loss)(maps, LABELS, MASK)
    assert torch.isfinite(value)
    value.backward()
    grad = maps["q"].grad[0, 0]
    # Gradient descent raises Q at both labelled pixels (row v, column u).
    assert grad[5, 4] < 0 and grad[11, 10] < 0
    assert torch.isfinite(grad).all()


def test_mlgsl_sees_unlabelled_pixels_only_through_the_normaliser():
    torch.manual_seed(0)
    maps = {
        k: torch.randn(1, 1, SIDE, SIDE, requires_grad=True) for k in ("q", "cos", "sin", "width")
    }
    loss_function("mlgsl")(maps, LABELS, MASK).backward()
    q = maps["q"].detach()[0, 0]
    sig = torch.sigmoid(q)
    labelled = torch.zeros(SIDE, SIDE, dtype=torch.bool)
    labelled[5, 4] = labelled[11, 10] = True
    # d/dq_j of k * log(sum Q) is k * Q'(q_j) / sum Q: one constant for every unlabelled j.
    ratio = maps["q"].grad[0, 0] / (sig * (1 - sig))
    expected = 2 / sig.sum()
    torch.testing.assert_close(ratio[~labelled], torch.full_like(ratio[~labelled], expected))
    for name in ("cos", "sin", "width"):
        grad = maps[name].grad[0, 0]
        assert (grad[~labelled] == 0).all() and (grad[labelled] != 0).any()


@pytest.mark.parametrize("loss", LOSSES)
def test_loss_weights_scale_only_their_own_term(loss):
    torch.manual_seed(1)
    base = {k: torch.randn(1, 1, SIDE, SIDE) for k in ("q", "cos", "sin", "width")}

    def grads(weights: LossWeights) -> dict[str, torch.Tensor]:
        maps = {k: v.clone().requires_grad_(True) for k, v in base.items()}
        loss_function(loss)(maps, LABELS, MASK, weights).backward()
        return {k: v.grad for k, v in maps.items()}

    paper, heavy = grads(LossWeights()), grads(LossWeights(angle=3.0, width=10.0))
    torch.testing.assert_close(heavy["q"], paper["q"])
    torch.testing.assert_close(heavy["cos"], 3.0 * paper["cos"])
    torch.testing.assert_close(heavy["sin"], 3.0 * paper["sin"])
    torch.testing.assert_close(heavy["width"], 10.0 * paper["width"])
    assert paper["width"].abs().sum() > 0


def test_negative_loss_weights_are_refused(tmp_path):
    with pytest.raises(ValueError, match="loss weights"):
        TrainArgs(data=tmp_path, out=tmp_path / "m.pt", width_weight=-1.0)


def test_padded_labels_do_not_count():
    maps = _maps(0.3)
    a = loss_function("mlgsl")(maps, LABELS, MASK)
    moved = LABELS.clone()
    moved[0, 2] = torch.tensor([7.0, 7.0, 1.0, 80.0])
    b = loss_function("mlgsl")(maps, moved, MASK)
    assert a.item() == pytest.approx(b.item())


def test_imgmse_targets_fill_the_centre_third_of_each_rectangle():
    labels = torch.tensor([[[8.0, 8.0, 0.0, 12.0]]])
    target = dense_targets(labels, torch.tensor([[True]]), SIDE, SIDE)
    q = target["q"][0, 0]
    # Along the closing axis (u) +- w/6 = 2 px; across it +- w/4 = 3 px.
    assert q[8, 6:11].tolist() == [1.0] * 5 and q[8, 5] == 0 and q[8, 11] == 0
    assert q[5:12, 8].tolist() == [1.0] * 7 and q[4, 8] == 0
    assert target["width"][0, 0, 8, 8] == pytest.approx(12 / 150)
    assert target["cos"][0, 0, 8, 8] == pytest.approx(1.0)
    assert q.sum() == 35


def test_peaks_are_local_maxima_best_first():
    quality = np.zeros((20, 20))
    quality[3, 4], quality[15, 12], quality[15, 13] = 0.9, 0.7, 0.69
    pixels = peak_pixels(quality, 2)
    assert pixels == [(3, 4), (15, 12)]
    maps = GraspMaps(quality, np.zeros((20, 20)), np.full((20, 20), 10.0))
    grasps = select_grasps(maps, 2)
    assert (grasps[0].u, grasps[0].v, grasps[0].quality) == (4.0, 3.0, 0.9)
    sampled = select_grasps(maps, 3, "sample", np.random.default_rng(0))
    assert {(g.v, g.u) for g in sampled} == {(3, 4), (15, 12), (15, 13)}
    assert [g.quality for g in sampled] == sorted((g.quality for g in sampled), reverse=True)
    with pytest.raises(ValueError, match="non-finite"):
        GraspMaps.from_network(np.full((4, 4), np.nan), *(np.zeros((4, 4)),) * 3)


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(1)
    model = build_model("fcn", "up")
    meta = {**_meta(), "sam": "up", "labels_per_image": 2}
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, meta)
    blob = torch.load(path, weights_only=True)
    assert blob["meta"]["labels_per_image"] == 2
    loaded, loaded_meta = load_checkpoint(path)
    x = torch.rand(1, 1, 32, 32)
    model.eval()
    with torch.no_grad():
        torch.testing.assert_close(model(x)["q"], loaded(x)["q"])
    assert loaded_meta == meta


def test_corrupt_or_mismatched_checkpoint_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match=r"bad\.pt: not a readable checkpoint"):
        load_checkpoint(bad)
    wrong = tmp_path / "wrong.pt"
    save_checkpoint(wrong, build_model("fcn"), _meta(arch="ggcnn2"))
    with pytest.raises(CheckpointError, match=r"wrong\.pt: weights do not fit a ggcnn2"):
        load_checkpoint(wrong)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    with pytest.raises(PlannerError, match="bad.pt"):
        load_planner("mlgsl", {"model": str(bad)})
    with pytest.raises(PlannerError, match="does not take the options model"):
        load_planner("random", {"model": str(bad)})


def test_learned_planner_returns_legal_grasps_best_first(tmp_path, small_dataset):
    torch.manual_seed(2)
    path = tmp_path / "m.pt"
    save_checkpoint(path, build_model("ggcnn2"), _meta("imgmse", "ggcnn2"))
    data = GraspDataset(small_dataset, "all", min_labels=0).data
    depth = data.depth(0)
    for selection in ("peak", "sample"):
        planner = load_planner("ggcnn2", {"model": str(path), "selection": selection})
        grasps = planner.plan(Observation(depth, {}), np.random.default_rng(0))
        assert len(grasps) == 5
        qualities = [g.quality for g in grasps]
        assert qualities == sorted(qualities, reverse=True)
        for g in grasps:
            assert 0 <= g.u < depth.shape[1] and 0 <= g.v < depth.shape[0]
            assert -math.pi / 2 <= g.angle <= math.pi / 2 and 0 <= g.width <= 150
    rng = np.random.default_rng(0)
    as_predicted = {"model": str(path), "width_scale": 1.0}
    plain = load_planner("ggcnn2", as_predicted).plan(Observation(depth, {}), rng)
    wide = load_planner("ggcnn2", {"model": str(path), "width_scale": 1.5})
    for a, b in zip(plain, wide.plan(Observation(depth, {}), rng), strict=True):
        assert (a.u, a.v, a.angle) == (b.u, b.v, b.angle)
        assert b.width == pytest.approx(min(1.5 * a.width, 150.0))
    assert load_planner("ggcnn2", {"model": str(path)}).width_scale == 2.0
    assert load_planner("learned", {"model": str(path)}).width_scale == 1.0
    with pytest.raises(PlannerError, match="width_scale must be positive"):
        load_planner("ggcnn2", {"model": str(path), "width_scale": 0.0})


def test_a_tiny_model_overfits_four_images(tmp_path, small_dataset):
    args = TrainArgs(
        data=small_dataset,
        out=tmp_path / "tiny.pt",
        arch="fcn",
        loss="mlgsl",
        # One label per image: with several, the smoothed peak of Q can fall between two
        # labelled pixels, where the width and angle heads were never trained.
        labels_per_image=1,
        epochs=300,
        batch_size=4,
        lr=3e-3,
        augment=False,
        val_fraction=0.0,
        # Fixed, so that the result does not depend on which tests set torch's threads.
        threads=2,
        # The initialisation these settings memorise the images under (He's leaves one of
        # the three unlearnt in 300 epochs at this learning rate).
        init="pytorch",
    )
    # val_fraction 0: the validation split is empty, so score the training images directly.
    with pytest.raises(Exception, match="no image"):
        train(args, progress=False)
    args = TrainArgs(**{**args.__dict__, "val_fraction": 0.25})
    result = train(args, progress=False)
    seen = GraspDataset(small_dataset, "train", val_fraction=0.25)
    scores = top_k(result.model, result.meta["q_activation"], seen)
    assert scores.top1 == 1.0, scores
    log = (tmp_path / "tiny.csv").read_text().splitlines()
    assert log[0].startswith("epoch,train_loss") and len(log) == args.epochs + 1
    first, last = float(log[1].split(",")[1]), float(log[-1].split(",")[1])
    assert last < first


def test_physical_scores_execute_sampled_grasps(tmp_path, small_dataset):
    torch.manual_seed(3)
    model = build_model("fcn").eval()
    val = GraspDataset(small_dataset, "val", val_fraction=0.25)
    scores = physical_scores(model, "sigmoid", val, samples=10)
    assert scores.grasps == 10 * len(val) and 0.0 <= scores.accuracy <= 1.0
    assert 0.0 <= scores.top1_success <= 1.0


def test_train_evaluate_and_show_from_the_command_line(tmp_path, small_dataset, run_cli):
    out = tmp_path / "cli.pt"
    trained = run_cli(
        "train", "--arch", "ggcnn2", "--loss", "imgmse", "--data", small_dataset,
        "--labels-per-image", "4", "--epochs", "1", "--physical-val", "1",
        "--width-weight", "10", "--out", out,
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr
    assert "val Top-1" in trained.stdout and "physical Top-1" in trained.stdout and out.exists()
    model, meta = load_checkpoint(out)
    assert meta["metrics"]["selected_by"] == "val_physical_top1"
    # trained channels-last, so loaded channels-last unless asked otherwise
    assert meta["channels_last"] is True and input_memory_format(model) == torch.channels_last
    reference, _ = load_checkpoint(out, channels_last=False)
    assert input_memory_format(reference) == torch.contiguous_format
    assert 0.0 <= meta["metrics"]["val_physical_top1"] <= 1.0
    assert meta["training"]["width_weight"] == 10.0
    evaluated = run_cli(
        "evaluate", "--model", out, "--data", small_dataset, "--physical", "1", "--samples", "4"
    )
    assert evaluated.returncode == 0, evaluated.stderr
    assert "Top-1" in evaluated.stdout and "physical: accuracy" in evaluated.stdout
    assert "width error" in evaluated.stdout and "physical Top-1" in evaluated.stdout
    picture = tmp_path / "show.png"
    shown = run_cli(
        "show", "--planner", "ggcnn2", "--model", out, "--objects", "primitives",
        "--image-size", "64", "--out", picture,
    )  # fmt: skip
    assert shown.returncode == 0, shown.stderr
    assert picture.stat().st_size > 1000
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    run = run_cli(
        "run", "--planner", "mlgsl", "--model", bad, "--protocol", "ci", "--out", tmp_path / "run"
    )
    assert run.returncode == 2 and "bad.pt" in run.stderr
    assert run.stderr.count("\n") == 1 and not (tmp_path / "run" / "trials.csv").exists()


def test_a_protocol_runs_with_a_learned_planner_and_records_its_model(tmp_path):
    from graspbench.protocols.runner import run_protocol
    from graspbench.protocols.spec import load_protocol

    torch.manual_seed(4)
    path = tmp_path / "m.pt"
    save_checkpoint(path, build_model("fcn"), _meta())
    protocol = load_protocol("ci").with_overrides(
        objects="primitives", trials_per_object=None, rounds=None, seed=None
    )
    out = tmp_path / "run"
    summary = run_protocol(
        protocol, "mlgsl", out, progress=False, planner_options={"model": str(path)}
    )
    assert summary.exists()
    config = (out / "config.json").read_text()
    assert str(path) in config
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 1 + 7  # one trial per primitive


@pytest.mark.parametrize(
    "name,arch,loss,k", [("mlgsl", "fcn", "mlgsl", 2), ("ggcnn2", "ggcnn2", "imgmse", 16)]
)
def test_shipped_checkpoints_load_and_say_how_they_were_trained(name, arch, loss, k):
    from graspbench.planners.learned import DEFAULT_CHECKPOINTS, MODELS_DIR

    path = MODELS_DIR / DEFAULT_CHECKPOINTS[name]
    blob = torch.load(path, weights_only=True)
    meta = blob["meta"]
    assert (meta["arch"], meta["loss"], meta["labels_per_image"]) == (arch, loss, k)
    assert meta["dataset"]["manifest_hash"] and meta["metrics"]["val_top1"] > 0
    card = path.with_suffix(".md").read_text()
    assert "graspbench train" in card and "graspbench dataset" in card
    planner = load_planner(name)
    depth = np.full((64, 64), 0.5, dtype=np.float32)
    depth[20:40, 28:36] = 0.45
    from graspbench.sim.camera import CameraIntrinsics

    intrinsics = CameraIntrinsics.for_view(64).as_dict()
    grasps = planner.plan(Observation(depth, intrinsics), np.random.default_rng(0))
    assert len(grasps) == 5


def test_a_checkpoint_of_another_architecture_is_refused_by_name(tmp_path):
    from graspbench.cli import main

    path = tmp_path / "fcn.pt"
    save_checkpoint(path, build_model("fcn"), _meta())
    with pytest.raises(PlannerError, match="holds a fcn network, not the ggcnn2 network"):
        load_planner("ggcnn2", {"model": str(path)})
    assert load_planner("learned", {"model": str(path)}).meta["arch"] == "fcn"
    assert load_planner("mlgsl", {"model": str(path)}).meta["arch"] == "fcn"
    argv = ["run", "--planner", "ggcnn2", "--model", str(path), "--protocol", "ci"]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 2
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("size", [(1, 16384), (4, 1000), (3, 17), (2, 11), (1, 1)])
def test_table_depth_is_torch_quantile_bit_for_bit(size):
    generator = torch.Generator().manual_seed(sum(size))
    for flat in (
        torch.rand(size, generator=generator),
        (0.7 - 0.05 * torch.rand(size, generator=generator)).round(decimals=3),  # many ties
    ):
        assert torch.equal(table_depth(flat), torch.quantile(flat, 0.9, dim=1))


@pytest.mark.parametrize("name", ["mlgsl", "ggcnn2"])
def test_channels_last_plans_the_reference_grasps(name):
    """The fast layout picks the same pixels, with angle and width equal to float rounding."""
    from graspbench.envs.planar_grasp import PlanarGraspEnv

    # The shipped checkpoints were trained channels-last, so they run that way by default.
    assert input_memory_format(load_planner(name).model) == torch.channels_last
    shipped = load_planner(name, {"channels_last": False})
    assert input_memory_format(shipped.model) == torch.contiguous_format
    fast = load_planner(name, {"channels_last": True})
    assert input_memory_format(fast.model) == torch.channels_last
    env = PlanarGraspEnv(objects="household", noise=True)
    try:
        for seed in range(3):
            obs, info = env.reset(seed=seed)
            observation = Observation(depth=obs["depth"], intrinsics=info["intrinsics"])
            expected = shipped.plan(observation, np.random.default_rng(0))
            got = fast.plan(observation, np.random.default_rng(0))
            assert [(g.u, g.v) for g in got] == [(g.u, g.v) for g in expected]
            for a, b in zip(got, expected, strict=True):
                assert a.angle == pytest.approx(b.angle, abs=1e-5)
                assert a.width == pytest.approx(b.width, rel=1e-5)
                assert a.quality == pytest.approx(b.quality, abs=1e-6)
    finally:
        env.close()


def test_patience_stops_where_the_full_run_last_improved_plus_patience(tmp_path, small_dataset):
    settings = dict(
        data=small_dataset, arch="fcn", loss="mlgsl", epochs=8, batch_size=4, lr=3e-3,
        val_fraction=0.25, threads=1,
    )  # fmt: skip
    full = train(TrainArgs(out=tmp_path / "full.pt", **settings), progress=False)
    assert full.meta["epochs_run"] == 8
    with open(tmp_path / "full.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    patience = 2
    best_epoch, expected = 0, len(rows)
    for row in rows:  # the rule, applied to the full run's log
        epoch = int(row["epoch"])
        best_epoch = epoch if row["best"] == "1" else best_epoch
        if epoch - best_epoch >= patience:
            expected = epoch
            break
    stopped = train(
        TrainArgs(out=tmp_path / "stopped.pt", patience=patience, **settings), progress=False
    )
    assert expected < settings["epochs"]  # the case stops early (its score peaks at epoch 1)
    assert stopped.meta["epochs_run"] == expected
    _, saved = load_checkpoint(tmp_path / "stopped.pt")  # the best epoch's: it had seen that many
    assert saved["epochs_run"] == saved["metrics"]["epoch"]
    with open(tmp_path / "stopped.csv", newline="") as handle:
        kept = list(csv.DictReader(handle))
    drop = ("seconds",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in kept] == [
        {k: v for k, v in r.items() if k not in drop} for r in rows[:expected]
    ]
    with pytest.raises(TrainingError, match="patience must be at least 1"):
        TrainArgs(data=".", out="x.pt", patience=0)
    assert stopped.meta["epochs_run"] - saved["epochs_run"] == patience
    assert stopped_by(expected, saved["epochs_run"], settings["epochs"], patience) == "patience"


def test_a_run_stops_by_patience_before_the_cap_and_by_the_cap_while_improving():
    assert stopped_by(8, 8, 8, 2) == "cap"  # still improving at the cap
    assert stopped_by(8, 6, 8, 2) == "patience"  # both hold at the cap: patience
    assert stopped_by(5, 3, 8, 2) == "patience"
    assert stopped_by(5, 4, 8, 2) is None
    assert stopped_by(8, 8, 8, None) == "cap" and stopped_by(7, 1, 8, None) is None


def _log_without_seconds(path):
    with open(path, newline="") as handle:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(handle)]


def test_a_resumed_run_equals_one_never_interrupted(tmp_path, small_dataset, run_cli):
    settings = dict(
        data=small_dataset, arch="fcn", loss="mlgsl", batch_size=4, lr=3e-3,
        val_fraction=0.25, threads=1, physical_val_images=1,
    )  # fmt: skip
    whole = train(TrainArgs(out=tmp_path / "whole.pt", epochs=3, **settings), progress=False)
    # One epoch, then resumed under the cap of three: the state of an interruption after
    # epoch 1, and a finished run continued under a higher cap.
    out = tmp_path / "parts.pt"
    train(TrainArgs(out=out, epochs=1, **settings), progress=False)
    assert state_path(out).is_file()
    (tmp_path / "parts.csv").write_text("epoch\n")  # a damaged log is rebuilt from the state
    # An interruption between an epoch's checkpoint and its state leaves the checkpoint
    # ahead of the state: resuming puts the state's best back before going on.
    ahead, ahead_meta = load_checkpoint(out)
    ahead_meta["metrics"]["epoch"] = 2
    save_checkpoint(out, ahead, ahead_meta)
    train(TrainArgs(out=out, epochs=1, **settings), progress=False, resume=True)
    assert load_checkpoint(out)[1]["metrics"]["epoch"] == 1
    parts = train(TrainArgs(out=out, epochs=3, **settings), progress=False, resume=True)
    assert parts.meta["epochs_run"] == 3
    assert [sitting["after_epoch"] for sitting in parts.meta["resumed"]] == [1]
    assert parts.meta["resumed"][0]["versions"]["torch"] == str(torch.__version__)
    assert _log_without_seconds(out.with_suffix(".csv")) == _log_without_seconds(
        tmp_path / "whole.csv"
    )
    for got, expected in zip(
        parts.model.state_dict().values(), whole.model.state_dict().values(), strict=True
    ):
        assert torch.equal(got, expected)
    _, best = load_checkpoint(out)
    _, best_whole = load_checkpoint(tmp_path / "whole.pt")
    assert best["metrics"] == best_whole["metrics"]
    # Finished under its cap: resuming trains nothing and leaves the files as they are.
    stamp = out.stat().st_mtime_ns
    again = train(TrainArgs(out=out, epochs=3, **settings), progress=False, resume=True)
    assert again.meta["epochs_run"] == 3 and out.stat().st_mtime_ns == stamp
    with pytest.raises(ResumeError, match="has trained 3 epochs, more than --epochs 2"):
        train(TrainArgs(out=out, epochs=2, **settings), resume=True)
    # Other settings are refused by name, through the command line in one line.
    with pytest.raises(ResumeError, match=r"other settings \(lr 0.003 -> 0.001\)"):
        train(TrainArgs(out=out, epochs=4, **{**settings, "lr": 1e-3}), resume=True)
    result = run_cli(
        "train", "--data", small_dataset, "--out", out, "--epochs", "4", "--seed", "1",
        "--resume",
    )  # fmt: skip
    assert result.returncode == 2 and "seed 0 -> 1" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    state_path(out).write_bytes(b"not a state")
    with pytest.raises(ResumeError, match="not a readable training state"):
        train(TrainArgs(out=out, epochs=4, **settings), resume=True)


def test_a_run_records_its_checkpoint_and_never_resumes_with_another(tmp_path):
    import json

    from conftest import TINY_ISOLATED

    from graspbench.protocols.runner import RunError, run_protocol
    from graspbench.protocols.spec import load_protocol

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY_ISOLATED)
    protocol = load_protocol(str(spec))
    path = tmp_path / "model.pt"
    torch.manual_seed(0)
    save_checkpoint(path, build_model("fcn"), _meta())
    options = {"model": str(path)}
    out = tmp_path / "run"
    run_protocol(protocol, "learned", out, progress=False, planner_options=options)
    recorded = json.loads((out / "config.json").read_text())["planner_files"]
    assert recorded["checkpoint"] == "model.pt" and len(recorded["checkpoint_sha256"]) == 16
    # The same checkpoint resumes (nothing left to do); another one at the same path does not.
    run_protocol(protocol, "learned", out, resume=True, progress=False, planner_options=options)
    torch.manual_seed(1)
    save_checkpoint(path, build_model("fcn"), _meta())
    with pytest.raises(RunError, match="other planner files"):
        run_protocol(protocol, "learned", out, resume=True, progress=False, planner_options=options)
    # A run made before the record existed is reused when finished, never continued.
    config = json.loads((out / "config.json").read_text())
    del config["planner_files"]
    (out / "config.json").write_text(json.dumps(config))
    run_protocol(protocol, "learned", out, resume=True, progress=False, planner_options=options)
    assert "planner_files" not in json.loads((out / "config.json").read_text())
    rows = (out / "trials.csv").read_text().splitlines()
    (out / "trials.csv").write_text("\n".join(rows[:-1]) + "\n")  # cut the last trial
    with pytest.raises(RunError, match="unfinished run that recorded no planner files"):
        run_protocol(protocol, "learned", out, resume=True, progress=False, planner_options=options)
