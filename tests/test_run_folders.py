"""Training runs and run folders as a user who kills, races and edits them meets them: one writer per folder,
interruptions that lose nothing, resumes that keep their settings, resource guards before any write, and every
file of a run folder validated when it is read back (one line, exit status 2)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import TINY, scenario_toml  # noqa: E402

from covermove import ruler as references  # noqa: E402
from covermove.cli import main  # noqa: E402
from covermove.errors import CovermoveError  # noqa: E402
from covermove.learning.config import TrainConfig  # noqa: E402
from covermove.learning.trainer import Trainer, train  # noqa: E402
from covermove.route.scenario import load_scenario  # noqa: E402


def small(tiny: Path, **overrides) -> TrainConfig:
    settings = dict(scenario=str(tiny), num_envs=32, rollout_steps=8, total_steps=32 * 8 * 2, eval_every=1,
                    checkpoint_seconds=1e9, torch_threads=1, seed=1)  # fmt: skip
    return TrainConfig(**{**settings, **overrides})


@pytest.fixture
def run(tiny: Path, tmp_path: Path) -> Path:
    """A finished two-update run."""
    folder = tmp_path / "run"
    Trainer(small(tiny), folder, log=lambda line: None).train(progress_bar=False)
    return folder


def cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_line_error(rc: int, err: str, *words: str) -> None:
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("covermove") and " error: " in err, err
    for word in words:
        assert word in err, err


def subprocess_cli(*argv: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "covermove.cli", *argv], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)  # fmt: skip


# --------------------------------------------------------------------------- one writer, nothing overwritten


def test_a_second_training_into_a_folder_in_use_is_refused(tiny, tmp_path, capsys):
    """While one trainer holds a folder, a second `train` into it is refused, naming the owner; after, it is free."""
    trainer = Trainer(small(tiny), tmp_path / "busy", log=lambda line: None)
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(tmp_path / "busy"), "--quiet")
    one_line_error(rc, err, "in use by another covermove process", f"pid {os.getpid()}")
    trainer.train(progress_bar=False)
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(tmp_path / "busy"), "--quiet", "--resume",
                     "--steps", "1024")  # fmt: skip
    assert rc == 0, err


def test_train_refuses_a_folder_that_is_not_a_run_and_leaves_it_alone(tiny, tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "config.json").write_text("my own settings")
    (folder / "notes.txt").write_text("keep me")
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(folder), "--quiet")
    one_line_error(rc, err, "already holds a run")
    assert (folder / "config.json").read_text() == "my own settings"
    (folder / "config.json").unlink()
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(folder), "--quiet")
    one_line_error(rc, err, "not empty and not a run folder")
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]
    rc, _, err = cli(capsys, "train", str(tiny), "--out", "", "--quiet")
    one_line_error(rc, err, "--out: empty folder name")


def test_an_out_folder_that_cannot_be_made_is_refused_before_anything_is_written(tiny, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(blocker / "run"), "--quiet")
    one_line_error(rc, err, "cannot use this training run")
    assert blocker.read_text() == "x"


# --------------------------------------------------------------------------- interruptions


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_writes_its_checkpoint_and_resumes(tiny, tmp_path, sig, status):
    """SIGINT or SIGTERM before any periodic checkpoint: the run finishes its update, writes a checkpoint and
    exits 128 + signal; --resume then continues from that update."""
    out = tmp_path / "run"
    proc = subprocess_cli("train", str(tiny), "--steps", "10000000", "--envs", "16", "--rollout-steps", "4",
                          "--checkpoint-seconds", "1000", "--out", str(out), "--quiet")  # fmt: skip
    deadline = time.time() + 120
    while time.time() < deadline:
        metrics = out / "metrics.csv"
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert "checkpoint written; continue with --resume" in err
    done = torch.load(out / "checkpoint.pt", weights_only=True)["progress"]
    rows = (out / "metrics.csv").read_text().splitlines()[1:]
    assert done["update"] >= 1 and int(rows[-1].split(",")[0]) == done["update"]
    resumed = subprocess_cli("train", str(tiny), "--out", str(out), "--resume", "--steps", str(done["env_steps"] + 128),
                             "--quiet")  # fmt: skip
    _, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err
    updates = [int(r.split(",")[0]) for r in (out / "metrics.csv").read_text().splitlines()[1:]]
    assert updates == list(range(1, done["update"] + 3))


def test_a_partial_metrics_row_from_a_kill_is_dropped_on_resume(run, tiny, capsys):
    """A run killed while appending leaves an unterminated last row: --resume drops it, the log stays readable."""
    metrics = run / "metrics.csv"
    with metrics.open("a") as handle:
        handle.write("1")  # the start of row 3, cut short (it would otherwise pass for update 1)
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", "--steps", "768", "--quiet")
    assert rc == 0, err
    rows = metrics.read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3"]
    assert all(len(r.split(",")) == len(rows[0].split(",")) for r in rows)


# --------------------------------------------------------------------------- resume keeps the run's settings


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--algo", "dppo"], "--algo dppo contradicts"),
        (["--robots", "3"], "--robots 3 contradicts"),
        (["--encoding", "scalar"], "--encoding scalar contradicts"),
        (["--no-shaping"], "--no-shaping off contradicts"),
        (["--envs", "64"], "--envs 64 contradicts"),
        (["--seed", "5"], "--seed 5 contradicts"),
        (["--random-starts", "0.2"], "--random-starts 0.2 contradicts"),
        (["--policy", "shared"], "--policy shared contradicts"),
        (["--value-norm", "on"], "--value-norm on contradicts"),
    ],
)
def test_resume_refuses_flags_that_contradict_the_run(run, tiny, capsys, flags, named):
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", *flags, "--quiet")
    one_line_error(rc, err, named, "which has")


def test_resume_refuses_another_scenario_and_says_when_a_run_is_finished(run, tiny, capsys):
    rc, _, err = cli(capsys, "train", "M1", "--out", str(run), "--resume", "--quiet")
    one_line_error(rc, err, "SCENARIO M1 contradicts", "trained on")
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", "--quiet")
    one_line_error(rc, err, "the run is finished", "--steps N or --minutes M")
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", "--quiet", "--algo", "hppo",
                     "--steps", "1024")  # fmt: skip
    assert rc == 0, err  # a flag equal to the run's value is fine; a larger budget continues
    assert torch.load(run / "checkpoint.pt", weights_only=True)["progress"]["env_steps"] == 1024


# --------------------------------------------------------------------------- resources and references


@pytest.mark.parametrize(
    ("top", "adversaries", "flags", "words"),
    [
        ({"route_length": 1_000_000, "max_steps": 1_000_000}, 1, [], ["training refused", "GiB"]),
        ({"route_length": 1_000_000, "max_steps": 1_000_000}, 1, ["--policy", "shared"], ["training refused"]),
        ({}, 1, ["--envs", "10000000"], ["training refused", "--envs"]),
    ],
)
def test_training_too_large_is_refused_at_once_before_anything_is_written(tmp_path, capsys, top, adversaries, flags,
                                                                           words):  # fmt: skip
    adversary = {"position": 8, "left": 5, "right": 5, "peak": 10}
    path = tmp_path / "big.toml"
    settings = {"route_length": 16, "n_robots": 2, "max_speed": 2.0, **top}
    path.write_text(scenario_toml([adversary] * adversaries, **settings))
    start = time.perf_counter()
    rc, _, err = cli(capsys, "train", str(path), "--out", str(tmp_path / "run"), "--quiet", *flags)
    one_line_error(rc, err, *words)
    assert time.perf_counter() - start < 10
    assert not (tmp_path / "run").exists()


def test_a_gap_against_the_baseline_says_so(tiny, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(references, "PREFERENCE", ("baseline",))
    rc, out, err = cli(capsys, "train", str(tiny), "--steps", "256", "--envs", "32", "--rollout-steps", "8",
                       "--out", str(tmp_path / "run"), "--quiet")  # fmt: skip
    assert rc == 0, err
    if "mean gap" in out:
        assert "(against the baseline (not the optimum))" in out
    assert "references for 2 robots: the baseline at 3 placement(s)" in err


# --------------------------------------------------------------------------- run-folder files are input


def test_config_settings_that_would_not_fit_are_refused_on_load(run, capsys):
    config = json.loads((run / "config.json").read_text())
    for key, value in (("hidden", 10**9), ("layers", 10**6)):
        (run / "config.json").write_text(json.dumps({**config, key: value}))
        rc, _, err = cli(capsys, "evaluate", str(run))
        one_line_error(rc, err, "config.json: describes a centralised network of")
    (run / "config.json").write_text(json.dumps({**config, "seed": -1}))
    rc, _, err = cli(capsys, "evaluate", str(run))
    one_line_error(rc, err, "config.json: seed must be an integer")
    (run / "config.json").write_text("[1, 2")
    rc, _, err = cli(capsys, "evaluate", str(run))
    one_line_error(rc, err, "config.json: malformed JSON")


def test_model_files_that_are_not_finite_weights_are_refused(run, capsys):
    model = run / "model.pt"
    state = torch.load(model, weights_only=True)
    torch.save([1, 2, 3], model)
    rc, _, err = cli(capsys, "evaluate", str(run))
    one_line_error(rc, err, "model.pt: not a model's weights")
    bad = dict(state)
    key = next(iter(bad))
    bad[key] = bad[key].clone().fill_(float("nan"))
    torch.save(bad, model)
    rc, _, err = cli(capsys, "evaluate", str(run))
    one_line_error(rc, err, "model.pt", "not finite")
    model.unlink()
    os.mkfifo(model)  # a FIFO would block a reader forever
    start = time.perf_counter()
    rc, _, err = cli(capsys, "evaluate", str(run))
    one_line_error(rc, err, "model.pt: not a regular file")
    assert time.perf_counter() - start < 20


def test_a_damaged_checkpoint_is_refused_and_the_metrics_are_kept(run, tiny, capsys):
    path = run / "checkpoint.pt"
    metrics = (run / "metrics.csv").read_text()
    state = torch.load(path, weights_only=True)
    for damage, words in (
        (lambda s: s["groups"][0]["envs"]["positions"].fill_(float("nan")), ["positions", "finite"]),
        (lambda s: s["progress"].update(update=-3), ["progress", "non-negative"]),
        (lambda s: s["groups"][0]["envs"]["steps"].fill_(-1), ["steps"]),
        (lambda s: s.pop("optimizer"), ["optimizer"]),
    ):
        broken = torch.load(path, weights_only=True)  # a fresh copy to damage
        damage(broken)
        torch.save(broken, path.with_name("damaged.pt"))
        path.with_name("damaged.pt").replace(path)
        rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", "--steps", "4096", "--quiet")
        one_line_error(rc, err, "checkpoint.pt", *words)
        assert (run / "metrics.csv").read_text() == metrics
        torch.save(state, path)


def test_garbage_metrics_and_references_are_refused_on_resume(run, tiny, capsys):
    metrics = run / "metrics.csv"
    good = metrics.read_bytes()
    metrics.write_bytes(b"\x00\xff\x13 binary")
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", "--steps", "4096", "--quiet")
    one_line_error(rc, err, "metrics.csv")
    lines = good.decode().splitlines()
    metrics.write_text("\n".join([lines[0], "garbage,row", *lines[1:]]) + "\n")
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", "--steps", "4096", "--quiet")
    one_line_error(rc, err, "metrics.csv: line 2")
    metrics.write_bytes(good)
    refs = run / "references.json"
    data = json.loads(refs.read_text())
    refs.write_text(json.dumps({**data, "references": {"2": [{"method": "exact", "cost": "cheap"}]}}))
    rc, _, err = cli(capsys, "train", str(tiny), "--out", str(run), "--resume", "--steps", "4096", "--quiet")
    one_line_error(rc, err, "references.json: expected")


def test_a_scenario_edited_after_training_is_refused(run, capsys):
    path = run / "scenario.toml"
    path.write_text(path.read_text().replace("peak = 10", "peak = 11"))
    for argv in (["evaluate", str(run)], ["solve", str(path), "--method", f"policy:{run}"]):
        rc, _, err = cli(capsys, *argv)
        one_line_error(rc, err, "scenario.toml: changed after training")
    # Deleting the references.json that records the digest does not let the edit through.
    (run / "references.json").unlink()
    for argv in (["evaluate", str(run)], ["solve", str(path), "--method", f"policy:{run}"]):
        rc, _, err = cli(capsys, *argv)
        one_line_error(rc, err, "references.json: missing")


# --------------------------------------------------------------------------- flags and the Python API


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["train", "M1", "--seed", str(2**64)], ["--seed: expected an integer in 0..4294967295"]),
        (["train", "M1", "--robots", "0"], ["a team size in 1..64"]),
        (["train", "M1", "--policy", "shared", "--observe-radius", "-1"], ["positive distance"]),
        (["train", "M1", "--observe-radius", "5"], ["belongs to the shared policy"]),
        (["train", "M1", "--critic-encoder", "actor"], ["belongs to the shared policy"]),
        (["train", "M1", "--teammates", "mean"], ["teammates belongs to the shared policy"]),
        (["train", "M1", "--policy", "shared", "--observe-radius", "5,inf,5"], ["listed twice"]),
        (["train", "M1", "--policy", "shared", "--observe-radius", "5,,inf"], ["positive distance or inf"]),
        (
            ["train", "M1", "--policy", "shared", "--robots", "2,3", "--envs", "4", "--observe-radius", "5,10,inf"],
            ["--envs 4: fewer worlds per team size than observation radii (3)"],
        ),
        (["evaluate", "no-run", "--robots", "2-1"], ["N ≤ M"]),
    ],
)
def test_bad_learning_flags_are_one_line(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    rc, _, err = cli(capsys, *argv)
    one_line_error(rc, err, *words)
    assert not (tmp_path / "runs").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_cuda_without_a_gpu_is_one_line(run, tiny, tmp_path, capsys):
    rc, _, err = cli(capsys, "train", str(tiny), "--device", "cuda", "--out", str(tmp_path / "gpu"), "--quiet")
    one_line_error(rc, err, "--device cuda: torch sees no CUDA device")
    assert not (tmp_path / "gpu").exists()
    rc, _, err = cli(capsys, "evaluate", str(run), "--device", "cuda")
    one_line_error(rc, err, "--device cuda")


def test_train_takes_a_config_or_a_dict_of_settings(tiny, tmp_path):
    summary = train(small(tiny).to_json(), tmp_path / "from-dict", progress_bar=False)
    assert summary["placements"] == 3
    with pytest.raises(CovermoveError, match="TrainConfig or a dict"):
        train("M1", tmp_path / "bad")  # type: ignore[arg-type]
    with pytest.raises(CovermoveError, match="wobble: unknown setting"):
        train({"wobble": 1}, tmp_path / "bad")


def test_dppo_on_a_non_integer_speed_names_the_flag_that_exists(tmp_path, capsys):
    path = tmp_path / "fast.toml"
    path.write_text(scenario_toml([{"position": 8, "left": 5, "right": 5, "peak": 10}], route_length=16, n_robots=2,
                                  max_speed=2.5))  # fmt: skip
    rc, _, err = cli(capsys, "train", str(path), "--algo", "dppo", "--out", str(tmp_path / "run"), "--quiet")
    one_line_error(rc, err, "dppo needs an integer max_speed", "--algo hppo")
    assert "--speed-levels" not in err


def test_a_policy_says_why_it_cannot_act(run, tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("peak = 10", "peak = 12"))  # same name, same team, other adversary
    rc, _, err = cli(capsys, "solve", str(other), "--method", f"policy:{run}")
    one_line_error(rc, err, "trained on tiny with 2 robots", "it cannot act on tiny: other adversaries")
    assert np.isfinite(load_scenario(str(other)).route_length)
