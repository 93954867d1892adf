import json
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch
from rich.console import Console
from safetensors.torch import save_file

from rlnav.algos.supervised import train as supervised
from rlnav.algos.supervised.config import load_config
from rlnav.algos.supervised.policy import load_classifier as load_run
from rlnav.algos.supervised.train import train_supervised
from rlnav.data.batch import to_batch
from rlnav.data.format import FrameDataset
from rlnav.eval.offline import evaluate_run, predict_logits
from rlnav.perception import get_backbone, known_backbones
from rlnav.perception.losses import normal_loss, scale_invariant_depth_loss
from rlnav.perception.registry import Backbone, PrimitiveClassifier
from rlnav.perception.registry import build_classifier as build_model
from rlnav.runs import RunError

QUIET = Console(quiet=True)
BUILTIN = ["direct-rgb", "direct-rgb-aux", "nature-cnn", "oracle", "two-stage", "two-stage-depth"]


def test_depth_loss_by_hand() -> None:
    # 1 image of 1x2 pixels: d = log(pred) - log(true) = (log 2, 0)
    true = torch.tensor([[[1.0, 1.0]]])
    log_pred = torch.log(torch.tensor([[[2.0, 1.0]]]))
    d = np.array([np.log(2.0), 0.0])
    n = 2
    expected = (d**2).sum() / n - d.sum() ** 2 / (2 * n**2) + (d[1] - d[0]) ** 2 / n
    assert float(scale_invariant_depth_loss(log_pred, true)) == pytest.approx(expected)
    # a global scale costs only through the first two terms: equal to 0 + 1/2 mean^2 ... here
    scaled = torch.log(torch.tensor([[[3.0, 3.0]]]))
    s = np.log(3.0)
    assert float(scale_invariant_depth_loss(scaled, true)) == pytest.approx(s**2 - s**2 / 2)


def test_depth_loss_ignores_unknown_pixels() -> None:
    true = torch.tensor([[[1.0, 0.0]]])  # second pixel unknown
    pred = torch.log(torch.tensor([[[2.0, 100.0]]]))
    d = np.log(2.0)
    assert float(scale_invariant_depth_loss(pred, true)) == pytest.approx(d**2 - d**2 / 2)


def test_normal_loss_by_hand() -> None:
    true = torch.tensor([[[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]]])  # (1, 1, 2, 3)
    pred = torch.tensor([[[[0.0, 0.0, 2.0], [0.0, 1.0, 0.0]]]])  # normalised inside
    assert float(normal_loss(pred, true)) == pytest.approx(-(1.0 + 0.0) / 2)


def test_flip_augmentation_maps_images_normals_and_labels() -> None:
    rng = np.random.default_rng(0)
    arrays = {
        "rgb": rng.integers(0, 255, (2, 4, 6, 3), dtype=np.uint8),
        "depth": rng.random((2, 4, 6)).astype(np.float32),
        "normal": rng.normal(size=(2, 4, 6, 3)).astype(np.float32),
        "label": np.array([0, 3]),
    }
    obs, label = to_batch(arrays, np.array([True, False]))
    assert label.tolist() == [4, 3]
    np.testing.assert_allclose(obs["rgb"][0].numpy(), arrays["rgb"][0, :, ::-1] / 255.0, rtol=1e-6)
    np.testing.assert_array_equal(obs["depth"][0].numpy(), arrays["depth"][0, :, ::-1])
    flipped = arrays["normal"][0, :, ::-1] * np.array([-1.0, 1.0, 1.0], np.float32)
    np.testing.assert_array_equal(obs["normal"][0].numpy(), flipped)
    np.testing.assert_array_equal(obs["normal"][1].numpy(), arrays["normal"][1])


@pytest.mark.parametrize("name", BUILTIN)
def test_every_backbone_forward_backward_and_feature_size(name) -> None:
    cls = get_backbone(name)
    backbone = cls(features_dim=32, height=40, width=48)
    obs = {
        "rgb": torch.rand(3, 40, 48, 3),
        "depth": torch.rand(3, 40, 48, 1) * 4 + 0.5,
        "normal": torch.nn.functional.normalize(torch.randn(3, 40, 48, 3), dim=-1),
    }
    feats = backbone({k: obs[k] for k in cls.obs_keys})
    assert feats.shape == (3, 32) == (3, backbone.features_dim)
    model = PrimitiveClassifier(backbone)
    loss = model({k: obs[k] for k in cls.obs_keys}).logsumexp(1).mean()
    for aux in backbone.aux_losses(obs, obs).values():
        loss = loss + aux
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert grads and all(g is not None for g in grads)
    # channels-first input, as stable-baselines3 hands image spaces, gives the same features
    backbone.eval()
    first = {k: obs[k].permute(0, 3, 1, 2) for k in cls.obs_keys}
    torch.testing.assert_close(backbone(first), backbone({k: obs[k] for k in cls.obs_keys}))


def test_direct_rgb_aux_adds_its_geometry_losses_to_the_classifiers_in_one_pass() -> None:
    """``direct-rgb-aux``: its features are direct RGB's layers (the shared pass gives the
    forward's features), and end-to-end training's loss is cross-entropy plus its depth and
    normal losses; frozen, or as plain direct RGB, the loss is cross-entropy alone."""
    from rlnav.algos.supervised.train import _loss

    torch.manual_seed(0)
    obs = {
        "rgb": torch.rand(4, 40, 48, 3),
        "depth": torch.rand(4, 40, 48, 1) * 4 + 0.5,
        "normal": torch.nn.functional.normalize(torch.randn(4, 40, 48, 3), dim=-1),
    }
    label = torch.tensor([0, 1, 2, 4])
    backbone = get_backbone("direct-rgb-aux")(features_dim=16, height=40, width=48)
    model = PrimitiveClassifier(backbone).eval()  # no dropout: the passes are comparable
    features, aux = backbone.features_and_aux(obs, obs)
    torch.testing.assert_close(features, backbone(obs))
    assert set(aux) == {"depth", "normal"} and all(bool(v.isfinite()) for v in aux.values())
    ce = torch.nn.functional.cross_entropy(model(obs), label)
    torch.testing.assert_close(_loss(model, "classifier", obs, label), ce + sum(aux.values()))
    # the same weights as plain direct RGB: cross-entropy alone
    plain = PrimitiveClassifier(get_backbone("direct-rgb")(features_dim=16, height=40, width=48))
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if ".geometry." not in k})
    plain.eval()
    torch.testing.assert_close(plain(obs), model(obs))
    torch.testing.assert_close(_loss(plain, "classifier", obs, label), ce)
    backbone.set_mode("frozen", backbone.state_dict())
    torch.testing.assert_close(_loss(model, "classifier", obs, label), ce)
    # over windows of 3 frames (stack fusion) every frame's geometry is a target
    from rlnav.algos.supervised.model import build_model

    fused = build_model("direct-rgb-aux", 16, 40, 48, fusion="stack", frames=3).eval()
    windows = {k: torch.stack([v, v.flip(0), v], 1) for k, v in obs.items()}  # (B, 3, ...)
    frames = {k: v.flatten(0, 1) for k, v in windows.items()}
    want = torch.nn.functional.cross_entropy(fused(windows), label) + sum(
        fused.backbone.aux_losses(frames, frames).values()
    )
    torch.testing.assert_close(_loss(fused, "classifier", windows, label), want)


def test_frozen_mode_has_no_gradients() -> None:
    backbone = get_backbone("direct-rgb")(features_dim=16)
    with pytest.raises(ValueError, match="needs weights"):
        backbone.set_mode("frozen")
    backbone.set_mode("frozen", backbone.state_dict())
    assert not any(p.requires_grad for p in backbone.parameters())
    backbone.train()
    assert not backbone.training
    with pytest.raises(ValueError, match="scratch, finetune, frozen"):
        backbone.set_mode("thawed")


def test_unknown_backbone_lists_known() -> None:
    known = "known: direct-rgb, direct-rgb-aux, nature-cnn, oracle, privileged-map, two-stage"
    with pytest.raises(KeyError, match=known):
        get_backbone("resnet-9000")


def test_entry_point_and_module_path_backbones(tmp_path, monkeypatch) -> None:
    pkg = tmp_path / "mybackbones"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        textwrap.dedent("""
        import torch
        from rlnav.perception.registry import Backbone

        class Tiny(Backbone):
            obs_keys = ("rgb",)

            def __init__(self, observation_space=None, features_dim=8, height=64, width=80):
                super().__init__(observation_space, features_dim, height, width)
                self.fc = torch.nn.Linear(3, features_dim)

            def forward(self, obs):
                return self.fc(obs["rgb"].float().mean(dim=(1, 2)))
    """)
    )
    dist = tmp_path / "mybackbones-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mybackbones\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[rlnav.backbones]\ntiny = mybackbones:Tiny\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "tiny" in known_backbones()
    cls = get_backbone("tiny")
    assert issubclass(cls, Backbone) and cls is get_backbone("mybackbones:Tiny")
    assert cls()({"rgb": torch.rand(2, 64, 80, 3)}).shape == (2, 8)
    sys.modules.pop("mybackbones", None)


def test_backbone_is_an_sb3_features_extractor() -> None:
    from stable_baselines3 import PPO

    env = gym.make("rlnav/Corridor-v0", obs_keys=["rgb"])
    model = PPO(
        "MultiInputPolicy",
        env,
        n_steps=16,
        batch_size=8,
        n_epochs=1,
        seed=0,
        policy_kwargs={
            "features_extractor_class": get_backbone("direct-rgb"),
            "features_extractor_kwargs": {"features_dim": 32},
        },
    )
    assert isinstance(model.policy.features_extractor, Backbone)
    model.learn(16)


def test_checkpoint_round_trip_gives_identical_predictions(tiny_data, tmp_path) -> None:
    torch.manual_seed(0)
    model = build_model("two-stage", 16).eval()
    run = tmp_path / "run"
    run.mkdir()
    save_file(
        {k: v.contiguous() for k, v in model.state_dict().items()}, str(run / "model.safetensors")
    )
    (run / "config.json").write_text(
        json.dumps(
            {
                "algo": "supervised",
                "backbone": "two-stage",
                "seed": 0,
                "image_size": [64, 80],
                "recipe": {"features_dim": 16},
                "finished": True,
            }
        )
    )
    loaded, _ = load_run(run)
    ds = FrameDataset.open(tiny_data["val"])
    np.testing.assert_array_equal(predict_logits(model, ds), predict_logits(loaded, ds))


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    from rlnav.data.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("data")
    collect(CollectConfig("corridor", "train", 96, 0), root / "train", console=QUIET)
    collect(CollectConfig("corridor", "val", 32, 1), root / "val", console=QUIET)
    return {"train": root / "train", "val": root / "val"}


def _cfg(tiny_data, **kw):
    return load_config(
        overrides={
            "epochs": 3,
            "stage1_epochs": 2,
            "batch_size": 16,
            "train_data": str(tiny_data["train"]),
            "val_data": str(tiny_data["val"]),
            "features_dim": 32,
            **kw,
        }
    )


@pytest.mark.expensive
def test_tiny_training_lowers_loss_is_deterministic_and_resumes(
    tiny_data, tmp_path, monkeypatch
) -> None:
    cfg = _cfg(tiny_data)
    a = train_supervised("two-stage", 7, tmp_path / "a", cfg, console=QUIET)
    rows = (a / "metrics.csv").read_text().splitlines()[1:]
    stage2 = [float(r.split(",")[2]) for r in rows if r.startswith("stage2")]
    stage1 = [float(r.split(",")[2]) for r in rows if r.startswith("stage1")]
    assert stage1[-1] < stage1[0] and stage2[-1] < stage2[0]
    assert (a / "tb").is_dir() and not (a / "checkpoint.pt").exists()

    # Interrupt a second run after its third epoch, then resume: the same weights as a, which
    # shows the training deterministic too (its first epochs ran in another call than a's).
    calls = {"n": 0}
    real_epoch = supervised._epoch

    def crashing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real_epoch(*args, **kwargs)

    monkeypatch.setattr(supervised, "_epoch", crashing)
    with pytest.raises(KeyboardInterrupt):
        train_supervised("two-stage", 7, tmp_path / "c", cfg, console=QUIET)
    monkeypatch.setattr(supervised, "_epoch", real_epoch)
    assert (tmp_path / "c" / "checkpoint.pt").exists()
    # --resume with another setting, seed or backbone is refused and leaves the run as it was
    from rlnav.runs import RunError

    before = (tmp_path / "c" / "checkpoint.pt").read_bytes()
    with pytest.raises(RunError, match=r"--resume with other settings \(batch_size, lr\)"):
        other = _cfg(tiny_data, lr=cfg.lr * 2, batch_size=cfg.batch_size + 1)
        train_supervised("two-stage", 7, tmp_path / "c", other, resume=True, console=QUIET)
    with pytest.raises(RunError, match="seed 7 run"):
        train_supervised("two-stage", 8, tmp_path / "c", cfg, resume=True, console=QUIET)
    with pytest.raises(RunError, match="supervised two-stage seed 7"):
        train_supervised("direct-rgb", 7, tmp_path / "c", cfg, resume=True, console=QUIET)
    assert (tmp_path / "c" / "checkpoint.pt").read_bytes() == before
    c = train_supervised("two-stage", 7, tmp_path / "c", cfg, resume=True, console=QUIET)
    assert (a / "model.safetensors").read_bytes() == (c / "model.safetensors").read_bytes()

    result = evaluate_run(str(a), tiny_data["val"], split="val")
    for key in ("accuracy", "top2_accuracy", "safe", "safe2m"):
        assert 0.0 <= result[key] <= 1.0
        low, high = result["intervals"][key]  # bootstrapped over the collector's windows
        assert low <= result[key] <= high and high - low < 0.6
    assert result["top2_accuracy"] >= result["accuracy"]
    assert np.array(result["confusion"]).sum() == 32
    assert "geometry" in result and result["geometry"]["abs_rel"] > 0
    for name in ("eval_val.json", "confusion_val.png", "examples_val.png"):
        assert (a / name).stat().st_size > 0


def test_random_baseline_eval(tiny_data, tmp_path) -> None:
    r = evaluate_run("random", tiny_data["val"], tmp_path / "r", seed=3, split="val")
    again = evaluate_run("random", tiny_data["val"], tmp_path / "r2", seed=3, split="val")
    assert r["accuracy"] == again["accuracy"] and r["variant"] == "random"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("epocs: 3\n", "did you mean 'epochs'"),
        ("lr: fast\n", "'lr' = 'fast' is not valid; expected float"),
        ("batch_size: 0\n", "out of range"),
        ("backbone_mode: thawed\n", "expected one of scratch, finetune, frozen"),
    ],
)
def test_recipe_errors(tmp_path, text, message) -> None:
    from rlnav.world import ConfigError

    bad = tmp_path / "r.yaml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(bad)


@pytest.mark.expensive
def test_frozen_and_finetune_start_from_another_run(tiny_data, tmp_path) -> None:
    from safetensors.torch import load_file

    base = train_supervised("direct-rgb", 0, tmp_path / "base", _cfg(tiny_data, epochs=1), QUIET)
    base_w = load_file(str(base / "model.safetensors"))

    frozen_cfg = _cfg(tiny_data, epochs=2, backbone_mode="frozen", init_from=str(base))
    frozen = load_file(
        str(
            train_supervised("direct-rgb", 1, tmp_path / "fr", frozen_cfg, QUIET)
            / "model.safetensors"
        )
    )
    for key, value in base_w.items():  # the backbone is the base run's, untouched; the head trained
        if key.startswith("backbone."):
            torch.testing.assert_close(frozen[key], value, rtol=0, atol=0)
    assert not torch.equal(frozen["head.weight"], base_w["head.weight"])

    fine_cfg = _cfg(tiny_data, epochs=1, backbone_mode="finetune", init_from=str(base))
    fine = load_file(
        str(
            train_supervised("direct-rgb", 1, tmp_path / "ft", fine_cfg, QUIET)
            / "model.safetensors"
        )
    )
    changed = [
        k for k in base_w if k.startswith("backbone.") and not torch.equal(fine[k], base_w[k])
    ]
    assert changed  # the backbone trained on from the base weights

    with pytest.raises(RunError, match="trained backbone 'direct-rgb', not 'oracle'"):
        train_supervised("oracle", 0, tmp_path / "x", frozen_cfg, QUIET)
    with pytest.raises(RunError, match="needs init_from"):
        train_supervised(
            "oracle", 0, tmp_path / "y", _cfg(tiny_data, backbone_mode="frozen"), QUIET
        )


def test_configure_torch_flushes_denormals() -> None:
    from rlnav.core.torch_setup import configure_torch

    tiny = torch.tensor([1e-39], dtype=torch.float32)  # a float32 denormal
    configure_torch(torch.get_num_threads())
    assert float(tiny * 1.0) == 0.0
    assert float(torch.tensor([1e-30]) * 1.0) == pytest.approx(1e-30)  # normal values untouched


def test_paper_table_means_intervals_and_geometry(tmp_path) -> None:
    from scipy import stats

    from rlnav.eval.paper_table import build_table

    def write(variant: str, seed: int, acc: float, geometry: bool) -> None:
        run = tmp_path / f"{variant}-seed{seed}"
        run.mkdir()
        result = {
            "variant": variant,
            "seed": seed,
            "frames": 10,
            "accuracy": acc,
            "top2_accuracy": acc,
            "safe": 0.5,
            "safe2m": 0.5,
        }
        if geometry:
            result["geometry"] = {"abs_rel": 0.1 * (seed + 1), "rmse_m": 1.0, "delta_1.25": 0.5}
        (run / "eval_test.json").write_text(json.dumps(result))

    for seed, acc in enumerate((0.60, 0.70)):
        write("two-stage", seed, acc, geometry=True)
        write("direct-rgb", seed, acc + 0.1, geometry=False)
    table = build_table(tmp_path, tmp_path / "out")
    mean, half = table["variants"]["two-stage"]["accuracy"]
    assert mean == pytest.approx(65.0)
    assert half == pytest.approx(stats.t.ppf(0.975, 1) * np.std([60, 70], ddof=1) / np.sqrt(2))
    assert table["variants"]["direct-rgb"]["accuracy"][0] == pytest.approx(75.0)
    assert list(table["variants"]) == ["two-stage", "direct-rgb"]  # the paper's order
    text = (tmp_path / "out" / "table.md").read_text()
    assert "| two-stage | 2 | 65.0 ± " in text and "64.07 / 82.11 / 92.08" in text
    assert "| two-stage | 0.150 ± " in text  # stage 1's table, even for one variant
    assert "normal mean" in text and "| — | — |" in text  # no normal metrics given
    assert (tmp_path / "out" / "table.png").stat().st_size > 0
