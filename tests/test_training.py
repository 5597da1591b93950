"""Training: overfitting, exact resume (also after SIGKILL), DDP on 2 CPU processes, checkpoint errors."""

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import walking_clip
from keytween.checkpoint import load_model, resolve
from keytween.cli import main
from keytween.data import Caption, MotionItem
from keytween.data.humanml3d import import_joints_folder
from keytween.errors import CheckpointError, InputError
from keytween.features import canonicalize, joints_to_features
from keytween.model import ModelConfig
from keytween.training import METRICS_FILE, TrainConfig, Trainer

CAPTIONS = ("a person walks forward", "someone walks and turns left", "a person turns to the right while walking")


def clips(count=8, frames=60):
    return [canonicalize(walking_clip(frames=frames, seed=i, turn=(i - count / 2) * 0.6)) for i in range(count)]


def items(count=8):
    return [
        MotionItem(f"clip{i}", joints_to_features(j, "absolute"), (Caption(CAPTIONS[i % 3]),), 20.0)
        for i, j in enumerate(clips(count))
    ]


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KEYTWEEN_CACHE", str(tmp_path / "cache"))


def small_config(**changes):
    values = dict(
        steps=8, batch_size=4, checkpoint_every=4, val_every=4, val_batches=1, warmup_steps=2, learning_rate=1e-3
    )
    return TrainConfig(**{**values, **changes})


def trainer(run_dir, config=None, resume=False, data=None):
    data = data or {"train": items(), "val": items(2)}
    return Trainer(
        run_dir,
        config or small_config(),
        ModelConfig.of_size("tiny"),
        resume=resume,
        items=data,
        tensorboard=False,
        progress=False,
    )


@pytest.mark.slow
def test_model_overfits_one_batch(tmp_path):
    run = Trainer(
        tmp_path / "run",
        small_config(),
        ModelConfig.of_size("small"),
        items={"train": items(), "val": items(2)},
        tensorboard=False,
        progress=False,
    )
    batch = run.batcher.batch(2, seed=0, step=0)
    optimizer = torch.optim.Adam(run.model.parameters(), lr=2e-3)
    losses = []
    for _ in range(300):
        loss = run.loss(run.model, batch.to("cpu"), step=0, purpose="overfit")  # same noise and t every time
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    # The loss (x0 and velocity terms) falls by orders of magnitude as the network memorises the batch.
    assert losses[-1] < losses[0] / 150 and losses[-1] < 0.015, (losses[0], losses[-1])


@pytest.mark.slow
def test_resume_gives_exactly_the_losses_of_an_unbroken_run(tmp_path):
    straight = trainer(tmp_path / "a").run()
    first = trainer(tmp_path / "b").run(until=4)
    assert first.end_step == 4 and resolve(tmp_path / "b").name == "ckpt-0000004"
    second = trainer(tmp_path / "b", resume=True).run()
    assert second.start_step == 4 and second.end_step == 8
    assert first.losses + second.losses == straight.losses
    logged = [json.loads(line) for line in (tmp_path / "b" / METRICS_FILE).read_text().splitlines()]
    assert [r["loss"] for r in logged if "loss" in r] == straight.losses
    a, b = load_model(tmp_path / "a"), load_model(tmp_path / "b")
    assert all(
        torch.equal(x, y) for x, y in zip(a.model.state_dict().values(), b.model.state_dict().values(), strict=True)
    )


@pytest.mark.slow
def test_run_folder_rules(tmp_path):
    with pytest.raises(InputError, match="nothing to resume"):
        trainer(tmp_path / "fresh", resume=True)
    trainer(tmp_path / "run", small_config(steps=2)).run()
    with pytest.raises(InputError, match="--resume"):
        trainer(tmp_path / "run")
    # Resuming may extend the number of steps, nothing else.
    longer = trainer(tmp_path / "run", small_config(steps=4), resume=True)
    assert longer.config.steps == 4 and longer.step == 2
    # A folder with other files in it is not taken over without force; a file is refused.
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "metrics.jsonl").write_text("my own notes\n")
    with pytest.raises(InputError, match="is not empty and holds no training run"):
        trainer(tmp_path / "mine")
    assert (tmp_path / "mine" / "metrics.jsonl").read_text() == "my own notes\n"
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        trainer(tmp_path / "afile")


@pytest.mark.slow
def test_checkpoints_and_exported_models_are_readable_by_others(tmp_path):
    # safetensors writes 0600 files by itself; a model folder shared or packaged must load for anyone.
    import os

    from keytween.checkpoint import export_model

    previous = os.umask(0o022)
    try:
        trainer(tmp_path / "run", small_config(steps=2)).run()
        exported = export_model(tmp_path / "run", tmp_path / "model")
    finally:
        os.umask(previous)
    for folder in (resolve(tmp_path / "run"), exported):
        for file in folder.glob("*.safetensors"):
            assert file.stat().st_mode & 0o777 == 0o644, file


@pytest.mark.slow
def test_exporting_over_a_model_folder_keeps_its_other_files(tmp_path):
    from keytween.checkpoint import export_model

    trainer(tmp_path / "run", small_config(steps=2)).run()
    model = tmp_path / "model"
    export_model(tmp_path / "run", model)
    (model / "LICENSE.md").write_text("CC BY-NC 4.0\n")
    (model / "notes").mkdir()
    (model / "notes" / "card.md").write_text("mine\n")
    weights = (model / "model.safetensors").read_bytes()
    with pytest.raises(InputError, match="use --force"):
        export_model(tmp_path / "run", model)
    export_model(tmp_path / "run", model, force=True)
    assert (model / "LICENSE.md").read_text() == "CC BY-NC 4.0\n"
    assert (model / "notes" / "card.md").read_text() == "mine\n"
    assert (model / "model.safetensors").read_bytes() == weights and (model / "config.json").exists()
    assert not model.with_name("model.tmp").exists()


@pytest.mark.slow
def test_checkpoint_errors_name_the_file(tmp_path):
    trainer(tmp_path / "run", small_config(steps=2)).run()
    folder = resolve(tmp_path / "run")
    weights = folder / "model.safetensors"
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="model.safetensors"):
        load_model(folder)
    weights.write_bytes(data)
    config = json.loads((folder / "config.json").read_text())
    config["model"]["channels"] = 32
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="do not match"):
        load_model(folder)
    (folder / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="config.json"):
        load_model(folder)
    with pytest.raises(CheckpointError, match="no such model"):
        load_model(tmp_path / "nowhere")


def dataset_folder(tmp_path: Path) -> Path:
    source = tmp_path / "joints"
    (source / "texts").mkdir(parents=True)
    for i, joints in enumerate(clips(10, frames=50)):
        np.save(source / f"{i:03d}.npy", joints.astype(np.float32))
        (source / "texts" / f"{i:03d}.txt").write_text(CAPTIONS[i % 3] + "\n")
    import_joints_folder(source, tmp_path / "hml")
    return tmp_path / "hml"


def train_command(data: Path, out: Path, steps: int, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "keytween",
        "train",
        "--data",
        f"humanml3d:{data}",
        "--out",
        str(out),
        "--size",
        "tiny",
        "--steps",
        str(steps),
        "--batch-size",
        "2",
        "--checkpoint-every",
        "3",
        "--val-every",
        "100",
        "--no-tensorboard",
        *extra,
    ]


def losses_of(run: Path) -> list[float]:
    """Logged training losses; a line cut short by SIGKILL is ignored."""
    file = run / METRICS_FILE
    records = []
    for line in file.read_text().splitlines() if file.is_file() else []:
        try:
            records.append(json.loads(line))
        except ValueError:
            continue
    return [r["loss"] for r in records if "loss" in r]


def run_until(command: list[str], env: dict, run: Path, condition) -> int:
    """Start a training process, SIGKILL it once condition(run) holds; return its exit code."""
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 180
    while process.poll() is None and time.monotonic() < deadline and not condition(run):
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert process.returncode == -signal.SIGKILL, process.stderr.read().decode()[-2000:]
    return process.returncode


def checkpoint_step(run: Path) -> int:
    latest = run / "latest"
    return int(latest.read_text().strip().split("-")[1]) if latest.is_file() else -1


@pytest.mark.slow
def test_sigkill_then_resume_loses_nothing(tmp_path):
    data = dataset_folder(tmp_path)
    env = {**os.environ, "KEYTWEEN_CACHE": str(tmp_path / "cache")}
    steps = 400  # far more than the test runs: every process is killed part-way
    killed = tmp_path / "killed"
    run_until(train_command(data, killed, steps), env, killed, lambda run: checkpoint_step(run) >= 6)
    resume_from = checkpoint_step(killed)
    assert 6 <= resume_from < steps
    target = resume_from + 6
    run_until(train_command(data, killed, steps, "--resume"), env, killed, lambda run: len(losses_of(run)) >= target)
    unbroken = tmp_path / "unbroken"
    run_until(train_command(data, unbroken, steps), env, unbroken, lambda run: len(losses_of(run)) >= target)
    # The killed run's log tail after its last checkpoint was dropped on resume and recomputed.
    assert losses_of(killed)[:target] == losses_of(unbroken)[:target]


def _descendants(pid: int) -> list[int]:
    """The processes (Linux's /proc) descended from pid."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            fields = stat.read_text().rsplit(")", 1)[1].split()
            parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = [], [pid]
    while frontier:
        children = [child for child, parent in parents.items() if parent in frontier]
        found += children
        frontier = children
    return found


@pytest.mark.slow
def test_ddp_two_cpu_processes_end_with_identical_weights(tmp_path):
    data = dataset_folder(tmp_path)
    env = {**os.environ, "KEYTWEEN_CACHE": str(tmp_path / "cache"), "OMP_NUM_THREADS": "1"}
    torchrun = Path(sys.executable).with_name("torchrun")
    with socket.socket() as probe:  # a free port: a fixed one may be held by another run on the machine
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    command = [
        str(torchrun),
        "--nnodes",
        "1",
        "--nproc_per_node",
        "2",
        "--rdzv-backend",
        "c10d",
        "--rdzv-endpoint",
        f"127.0.0.1:{port}",
        "--rdzv-id",
        "keytween-test",
        "-m",
        "keytween",
        "train",
        *train_command(data, tmp_path / "ddp", 4)[4:],
    ]
    # Four training steps take ~10 s (~35 s on busy cores). A run that has not ended after 240 s is hung:
    # its ranks (each in a session of its own) are sent SIGABRT, on which Python's faulthandler prints
    # each thread's stack, so the failure says where they hung (once seen in CI after the ranks had
    # written their last checkpoint); then torchrun and its ranks are killed.
    env["PYTHONFAULTHANDLER"] = "1"
    hung_after = 240
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, stderr = process.communicate(timeout=hung_after)
    except subprocess.TimeoutExpired:
        ranks = _descendants(process.pid)
        for pid in ranks:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGABRT)
        time.sleep(5)
        for pid in [process.pid, *ranks]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        _, stderr = process.communicate()
        pytest.fail(f"torchrun did not end within {hung_after} s; its ranks' stacks at SIGABRT:\n{stderr[-12000:]}")
    # Each rank's own lines first (torchrun's summary at the end only names the failing rank).
    ranks = "\n".join(line for line in stderr.splitlines() if line.startswith("[rank"))
    assert process.returncode == 0, (ranks[-6000:], stderr[-2000:])
    record = json.loads((tmp_path / "ddp" / "ddp_check.json").read_text())
    assert record["world_size"] == 2 and record["step"] == 4
    first, second = record["weight_checksums"]
    assert first == second
    assert resolve(tmp_path / "ddp").name == "ckpt-0000004"


def test_train_command_bad_input(tmp_path, capsys):
    assert main(["train", "--data", "nowhere:x", "--out", str(tmp_path / "r")]) == 2
    assert "unknown data source" in capsys.readouterr().err
    assert main(["train", "--data", f"humanml3d:{tmp_path / 'missing'}", "--out", str(tmp_path / "r")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "r"), "--steps", "0"]) == 2
    assert "--steps must be at least 1" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "r"), "--lr", "nan"]) == 2
    assert "--lr must be a finite number" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "r"), "--ema-decay", "1.5"]) == 2
    assert "--ema-decay must be at least 0 and below 1" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "r"), "--data", "builtin@0"]) == 2
    assert "weight must be a positive number" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "r"), "--init-from", "shipped", "--size", "tiny"]) == 2
    assert "--init-from takes the model's settings" in capsys.readouterr().err


def _distance(a: dict, b: dict) -> float:
    return float(sum((a[k].float() - b[k].float()).pow(2).sum() for k in a) ** 0.5)


@pytest.mark.slow
def test_the_ema_warms_up_so_a_short_run_exports_trained_weights(tmp_path):
    from keytween.training import ema_decay

    config = small_config(steps=30, checkpoint_every=30, val_every=30)
    assert ema_decay(config, 0) == pytest.approx(0.1) and ema_decay(config, 10) == pytest.approx(11 / 20)
    assert ema_decay(config, 10**6) == config.ema_decay
    assert ema_decay(TrainConfig(ema_warmup=False), 0) == 0.999
    run = trainer(tmp_path / "run", config)
    start = {k: v.clone() for k, v in run.model.state_dict().items()}
    run.run()
    raw, ema = run.model.state_dict(), run.ema.module.state_dict()
    # Without the warm-up a 0.999 EMA of 30 steps is 97 % its starting point; with it the EMA is near the
    # trained weights.
    assert _distance(ema, raw) < 0.35 * _distance(start, raw)


@pytest.mark.slow
def test_fine_tuning_starts_from_the_model_and_keeps_its_normalizer(tmp_path):
    base = trainer(tmp_path / "base", small_config(steps=4, checkpoint_every=4))
    base.run()
    exported = resolve(tmp_path / "base")
    other = {
        "train": [
            MotionItem(
                f"walk{i}",
                joints_to_features(j + np.array([0.0, 0.1, 0.0]), "absolute"),
                (Caption("a person walks"),),
                20.0,
            )
            for i, j in enumerate(clips(4))
        ],
        "val": items(2),
    }
    tuned = Trainer(
        tmp_path / "tuned",
        small_config(init_from=str(exported)),
        ModelConfig.of_size("small"),
        items=other,
        tensorboard=False,
        progress=False,
    )
    loaded = load_model(exported)
    assert tuned.model_config == loaded.model_config  # the model's settings, not the ones passed
    np.testing.assert_array_equal(tuned.normalizer.mean, loaded.normalizer.mean)
    for key, value in loaded.model.state_dict().items():
        assert torch.equal(tuned.model.state_dict()[key], value)
    tuned.run()
    assert json.loads((tmp_path / "tuned" / "run_config.json").read_text())["train"]["init_from"] == str(exported)


@pytest.mark.slow
def test_fine_tuning_can_add_the_interpolation_pathway_and_resume(tmp_path):
    """--init-from with --interpolation: the initial model's weights and outputs, the new pathway at zero,
    trained from there; the run resumes with the pathway (its saved settings)."""
    base = trainer(tmp_path / "base", small_config(steps=4, checkpoint_every=4))
    base.run()
    exported = resolve(tmp_path / "base")
    loaded = load_model(exported)
    config = small_config(init_from=str(exported), steps=4, checkpoint_every=2)
    tuned = Trainer(
        tmp_path / "tuned",
        config,
        ModelConfig.of_size("tiny", interpolation=True),
        items={"train": items(), "val": items(2)},
        tensorboard=False,
        progress=False,
    )
    assert tuned.model_config.interpolation and tuned.model_config.channels == loaded.model_config.channels
    for key, value in loaded.model.state_dict().items():
        assert torch.equal(tuned.model.state_dict()[key], value)
    assert not tuned.model.interpolation_gate.any()
    result = tuned.run(time_limit=None)
    gate = tuned.model.interpolation_gate.detach().clone()
    assert gate.abs().sum() > 0  # the pathway learns
    resumed = Trainer(
        tmp_path / "tuned", config, ModelConfig.of_size("tiny"), resume=True, items={"train": items(), "val": items(2)},
        tensorboard=False, progress=False,
    )  # fmt: skip
    assert resumed.model_config.interpolation and resumed.step == result.end_step
    assert torch.equal(resumed.model.interpolation_gate, gate)


@pytest.mark.slow
def test_the_interpolation_pathway_can_learn_faster_than_the_network(tmp_path):
    """interpolation_lr_scale puts the pathway's parameters in a group of their own at a scaled learning
    rate: the same fine-tune moves its output share further, and the other weights the same way."""
    base = trainer(tmp_path / "base", small_config(steps=4, checkpoint_every=4))
    base.run()
    exported = str(resolve(tmp_path / "base"))
    gates = {}
    for scale in (1.0, 100.0):
        tuned = Trainer(
            tmp_path / f"tuned{scale:g}",
            small_config(init_from=exported, steps=4, checkpoint_every=4, interpolation_lr_scale=scale),
            ModelConfig.of_size("tiny", interpolation=True),
            items={"train": items(), "val": items(2)},
            tensorboard=False,
            progress=False,
        )
        tuned.run()
        groups = tuned.optimizer.param_groups
        assert [g["scale"] for g in groups] == ([1.0] if scale == 1.0 else [1.0, scale])
        assert groups[-1]["lr"] == pytest.approx(groups[0]["lr"] * scale)
        gates[scale] = float(tuned.model.interpolation_gate.detach().abs().mean())
    assert gates[100.0] > 5 * gates[1.0] > 0


@pytest.mark.slow
def test_train_prints_clips_hours_and_captions_per_split_and_source(tmp_path, capsys):
    from keytween.bvh import save_bvh
    from keytween.motion import Motion

    folder = tmp_path / "mocap"
    folder.mkdir()
    for i in range(10):
        save_bvh(Motion(walking_clip(frames=40, seed=i), 20.0), folder / f"w{i}.bvh")
    (folder / "captions.json").write_text(json.dumps({f"w{i}.bvh": ["a person walks"] for i in range(10)}))
    argv = [
        "train",
        "--data",
        f"bvh:{folder}@2",
        "--out",
        str(tmp_path / "run"),
        "--steps",
        "1",
        "--size",
        "tiny",
        "--batch-size",
        "2",
        "--no-tensorboard",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"train: bvh:{folder}: " in out and "clips" in out and "captions" in out
    saved = json.loads((tmp_path / "run" / "run_config.json").read_text())["train"]
    assert saved["data"] == [f"bvh:{folder}@2"]
    resume = [
        "train",
        "--data",
        f"bvh:{folder}@2",
        "--out",
        str(tmp_path / "run"),
        "--steps",
        "2",
        "--size",
        "tiny",
        "--batch-size",
        "2",
        "--no-tensorboard",
        "--resume",
    ]
    assert main(resume) == 0


def test_the_position_term_measures_world_joints_in_metres(tmp_path):
    """position_error is the mean squared joint distance in metres of what two feature batches decode to:
    a root moved 0.3 m sideways moves every joint 0.3 m (0.09 m²); a clip against itself scores 0."""
    from keytween.features import ROOT_XZ

    run = trainer(tmp_path / "run", small_config(position_weight=1.0))
    batch = run.batcher.batch(3, seed=0, step=0)
    moved = run.normalizer.denormalize(batch.motion.clone())
    moved[..., ROOT_XZ.start] += 0.3
    moved = run.normalizer.normalize(moved)
    assert float(run.position_error(batch.motion, batch.motion, batch.frame_mask)) == 0.0
    assert float(run.position_error(moved, batch.motion, batch.frame_mask)) == pytest.approx(0.09, rel=1e-4)


def test_the_position_term_trains_the_root_onto_its_path(tmp_path):
    """With the position term the same overfit run ends with the decoded root closer to the real one."""
    errors = {}
    for weight in (0.0, 10.0):
        run = trainer(tmp_path / f"w{weight:g}", small_config(position_weight=weight))
        batch = run.batcher.batch(2, seed=0, step=0)
        torch.manual_seed(0)
        optimizer = torch.optim.Adam(run.model.parameters(), lr=2e-3)
        for _ in range(60):
            loss = run.loss(run.model, batch.to("cpu"), step=0, purpose="overfit")
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        with torch.no_grad():
            predicted = run.model(
                run.schedule.add_noise(batch.motion, torch.zeros_like(batch.motion), torch.zeros(2, dtype=torch.long)),
                torch.zeros(2, dtype=torch.long),
                run.conditions(batch, torch.zeros(2, dtype=torch.bool)),
            )
            errors[weight] = float(run.position_error(predicted, batch.motion, batch.frame_mask))
    assert errors[10.0] < errors[0.0]
