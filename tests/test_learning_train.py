"""Training end to end on a tiny scenario: it learns, it is reproducible, it resumes, and the CLI drives it."""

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

from covermove.cli import main  # noqa: E402
from covermove.errors import CovermoveError  # noqa: E402
from covermove.learning.config import TrainConfig  # noqa: E402
from covermove.learning.rollout import explore_starts  # noqa: E402
from covermove.learning.trainer import Trainer  # noqa: E402
from covermove.solvers import solve  # noqa: E402


def small(tiny: Path, **overrides) -> TrainConfig:
    settings = dict(
        scenario=str(tiny), num_envs=64, rollout_steps=16, total_steps=64 * 16 * 4, eval_every=2,
        checkpoint_seconds=1e9, torch_threads=1, seed=3,
    )  # fmt: skip
    settings.update(overrides)
    return TrainConfig(**settings)


def state_dicts_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["hppo", "dppo"])
def test_seeded_training_beats_full_speed_within_a_minute(tiny, tmp_path, algo):
    """A seeded run of under a minute on CPU ends below the full-speed plan at every placement, all finished."""
    config = small(tiny, algo=algo, num_envs=128, rollout_steps=32, total_steps=150_000, eval_every=20,
                   learning_rate=1e-3)  # fmt: skip
    summary = Trainer(config, tmp_path / algo).train(progress_bar=False)
    assert summary["finished"] == summary["placements"] == 3
    evaluation = json.loads((tmp_path / algo / "evaluation.json").read_text())
    for row in evaluation["rows"]:
        full_speed = solve(str(tiny), "full-speed", adversary_positions=row["adversary_positions"]).cost
        assert row["cost"] < full_speed - 1.0, (row, full_speed)
        if algo == "dppo":  # integer speeds: never below the optimum over the integer lattice
            assert row["gap"] >= -1e-9


def test_same_seed_same_run(tiny, tmp_path):
    """Two runs with the same seed on CPU give identical weights and metrics."""
    Trainer(small(tiny), tmp_path / "a").train(progress_bar=False)
    Trainer(small(tiny), tmp_path / "b").train(progress_bar=False)
    a = torch.load(tmp_path / "a" / "model.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "model.pt", weights_only=True)
    assert state_dicts_equal(a, b)
    strip = lambda text: [line.split(",")[:2] + line.split(",")[4:] for line in text.splitlines()]  # noqa: E731
    # Wall-clock columns differ; everything else is the same.
    a_rows = strip((tmp_path / "a" / "metrics.csv").read_text())
    b_rows = strip((tmp_path / "b" / "metrics.csv").read_text())
    assert a_rows == b_rows


def test_resume_continues_exactly_where_the_checkpoint_left(tiny, tmp_path):
    """Two updates, a checkpoint, then resume to four: the same weights as four updates straight.

    (Schedules are flat here: annealed ones depend on the budget, which resuming with a larger one changes.)
    """
    flat = {"anneal_lr": False, "entropy_coef_final": 0.01, "random_starts": 0.0}
    straight = tmp_path / "straight"
    Trainer(small(tiny, **flat), straight).train(progress_bar=False)
    split = tmp_path / "split"
    Trainer(small(tiny, total_steps=64 * 16 * 2, **flat), split).train(progress_bar=False)
    Trainer(small(tiny, **flat), split, resume=True).train(progress_bar=False)
    a = torch.load(straight / "model.pt", weights_only=True)
    b = torch.load(split / "model.pt", weights_only=True)
    assert state_dicts_equal(a, b)
    lines = (split / "metrics.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:]] == ["1", "2", "3", "4"]


def test_an_interrupted_run_resumes_exactly_with_its_schedules_and_exploring_starts(tiny, tmp_path):
    """A run stopped after two of its four updates and resumed gives the weights of four updates straight:
    annealed step size, entropy and exploring starts (their random stream and flags) are all checkpointed."""

    class StopsEarly(Trainer):
        def _budget_spent(self, elapsed: float) -> bool:
            return self.progress.update >= 2 or super()._budget_spent(elapsed)

    config = small(tiny, random_starts=1.0)
    Trainer(config, tmp_path / "straight").train(progress_bar=False)
    StopsEarly(config, tmp_path / "split").train(progress_bar=False)
    Trainer(config, tmp_path / "split", resume=True).train(progress_bar=False)
    a = torch.load(tmp_path / "straight" / "model.pt", weights_only=True)
    b = torch.load(tmp_path / "split" / "model.pt", weights_only=True)
    assert state_dicts_equal(a, b)


def test_exploring_starts_begin_episodes_at_random_integer_positions(tiny, tmp_path):
    """Worlds that reset start at random integer positions in [0, L) with the given probability; the
    episodes reported are only those that began at the scenario's start."""
    trainer = Trainer(small(tiny, algo="dppo", num_envs=256), tmp_path / "run")
    (group,) = trainer.groups
    envs = group.envs
    reset = np.zeros(256, dtype=bool)
    reset[:200] = True
    explore_starts(group, reset, 1.0, trainer.start_rng)
    moved = envs.robot_positions[:200]
    assert np.all(moved == np.floor(moved)) and moved.min() == 0 and moved.max() == 15
    assert len(np.unique(moved)) == 16  # every integer cell of [0, 16) is drawn
    np.testing.assert_array_equal(envs.robot_positions[200:], 0)
    np.testing.assert_array_equal(group.random_start, reset)
    explore_starts(group, reset, 0.0, trainer.start_rng)
    assert not group.random_start.any()
    # Half the resets start at random: the episodes a roll-out reports began at 0, so they cost at least the
    # cheapest crossing from 0 (the optimum), while random starts would often be far cheaper.
    optimum = min(solve(str(tiny), "exact", adversary_positions=[z]).cost for z in (7, 8, 9))
    group.random_start[:] = True  # the episodes under way count as random starts too
    _, episodes = trainer.collect(0.5)
    for _ in range(3):
        episodes += trainer.collect(0.5)[1]
    trainer.close()
    finished = [c for c, done in episodes if done]
    assert finished and min(finished) >= optimum - 1e-9


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_last_checkpoint(tiny, tmp_path):
    """SIGKILL during training, then --resume: the run finishes, losing at most one checkpoint interval."""
    out = tmp_path / "killed"

    def argv(steps: int) -> list[str]:
        return [sys.executable, "-m", "covermove.cli", "train", str(tiny), "--algo", "dppo", "--steps", str(steps),
                "--envs", "64", "--out", str(out), "--quiet", "--checkpoint-seconds", "0.5"]  # fmt: skip

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(argv(3_000_000), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # Kill once a checkpoint with progress exists (the first one is written before any update); polling on
    # what is on disk rather than sleeping a fixed time keeps this independent of the machine's speed.
    deadline, seen = time.time() + 120, 0
    while time.time() < deadline and seen == 0 and proc.poll() is None:
        time.sleep(0.2)
        if (out / "checkpoint.pt").exists():
            seen = torch.load(out / "checkpoint.pt", weights_only=True)["progress"]["env_steps"]
    time.sleep(0.3)  # mid-interval, so the kill can land during a roll-out, an update or a write
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert seen > 0, "no checkpoint with progress within 120 s"
    done = torch.load(out / "checkpoint.pt", weights_only=True)["progress"]["env_steps"]
    assert done >= seen
    leftovers = [p.name for p in out.iterdir() if p.name.endswith(".tmp")]
    assert leftovers == [] or all(p.startswith(".") for p in leftovers)
    resumed = subprocess.run([*argv(done + 64 * 64 * 2), "--resume"], env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    final = torch.load(out / "checkpoint.pt", weights_only=True)["progress"]["env_steps"]
    assert final >= done + 64 * 64 * 2
    rows = (out / "metrics.csv").read_text().splitlines()[1:]
    updates = [int(r.split(",")[0]) for r in rows]
    assert updates == list(range(1, len(updates) + 1))  # no gap, no duplicate after the trim


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_train_evaluate_and_solve_with_the_policy(tiny, tmp_path, capsys, monkeypatch):
    """covermove train, evaluate --json and solve --method policy:RUN_DIR agree on the learned team's cost."""
    monkeypatch.chdir(tmp_path)
    rc, out, err = run_cli(capsys, "train", str(tiny), "--algo", "hppo", "--steps", "8192", "--envs", "64",
                           "--out", "run", "--quiet")  # fmt: skip
    assert rc == 0, err
    assert "evaluation at 3 placement(s)" in out
    for name in ("config.json", "scenario.toml", "references.json", "metrics.csv", "evaluation.json",
                 "checkpoint.pt", "model.pt"):  # fmt: skip
        assert (tmp_path / "run" / name).is_file(), name
    rc, out, err = run_cli(capsys, "evaluate", "run", "--all-positions", "--json")
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["placements"] == 3
    reference = next(r for r in summary["rows"] if r["adversary_positions"] == [8.0])
    rc, out, err = run_cli(capsys, "solve", "run/scenario.toml", "--method", "policy:run", "--json")
    assert rc == 0, err
    solved = json.loads(out)
    assert solved["finished"] == reference["finished"]
    assert solved["steps"] == reference["steps"]
    if solved["finished"]:
        assert solved["cost"] == pytest.approx(reference["cost"], rel=1e-6)  # float32 nets: batch size shows in ulps
    rc, out, err = run_cli(capsys, "solve", "run/scenario.toml", "--method", "policy:run", "--move", "3:7", "--json")
    assert rc == 0, err
    assert json.loads(out)["details"]["mode"] == "closed loop"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "no-such-run"], "no such run folder"),
        (["train", "M1", "--steps", "0"], "positive integer"),
        (["train", "M1", "--minutes", "nan"], "positive finite number"),
        (["train", "M1", "--random-starts", "1.5"], "in [0, 1]"),
        (["train", "M1", "--robots", "2,3"], "several team sizes need the shared policy"),
        (["train", "M1", "--policy", "shared", "--robots", "2,2"], "listed twice"),
        (["train", "M1", "--out", "fresh", "--resume"], "nothing to resume"),
        (["solve", "M1", "--method", "policy:no-such-run"], "no such run folder"),
        (["solve", "M1", "--method", "policy"], "needs an argument"),
    ],
)
def test_cli_learning_errors_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    """Bad learning commands: one line on stderr, exit status 2."""
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_cli(capsys, *argv)
    assert rc == 2 and err.count("\n") == 1 and message in err, err


def test_a_run_folder_is_refused_twice_and_a_foreign_checkpoint_is_a_clean_error(tiny, tmp_path, capsys):
    """Training into a folder that holds a run is refused; a corrupt model file is one clean error."""
    Trainer(small(tiny, total_steps=1024), tmp_path / "run").train(progress_bar=False)
    rc, _, err = run_cli(capsys, "train", str(tiny), "--out", str(tmp_path / "run"), "--quiet")
    assert rc == 2 and "already holds a run" in err
    (tmp_path / "run" / "model.pt").write_bytes(b"not a checkpoint")
    rc, _, err = run_cli(capsys, "evaluate", str(tmp_path / "run"))
    assert rc == 2 and "model.pt" in err and err.count("\n") == 1


def test_a_model_that_does_not_fit_the_run_is_one_line(tiny, tmp_path, capsys):
    """model.pt with weights of another network (another observation width) is a one-line error."""
    run = tmp_path / "run"
    Trainer(small(tiny, total_steps=2048), run).train(progress_bar=False)
    rc, _, err = run_cli(capsys, "evaluate", str(run), "--all-positions", "--json")
    assert rc == 0, err
    state = torch.load(run / "model.pt", weights_only=True)
    state["actor.0.table"] = state["actor.0.table"][:-2]
    torch.save(state, run / "model.pt")
    rc, _, err = run_cli(capsys, "evaluate", str(run))
    assert rc == 2 and "model.pt" in err and "does not fit" in err and err.count("\n") == 1, err


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ({"random_starts": -0.1}, "random_starts must be a finite number in [0, 1]"),
        ({"random_starts": 1.5}, "random_starts must be a finite number in [0, 1]"),
        ({"gamma": 0.0}, "gamma must be a finite number in (0, 1]"),
        ({"num_envs": 0}, "num_envs must be a positive integer"),
        ({"algo": "sac"}, "algo must be one of"),
    ],
)
def test_bad_training_settings_are_one_sentence(setting, message):
    with pytest.raises(CovermoveError) as excinfo:
        TrainConfig(**setting)
    assert str(excinfo.value).startswith(f"training config: {message}")


def test_unknown_settings_in_a_config_are_refused():
    data = TrainConfig().to_json()
    assert TrainConfig.from_json(data) == TrainConfig()
    with pytest.raises(CovermoveError, match=r"config\.json: wobble: unknown setting"):
        TrainConfig.from_json({**data, "wobble": 1})
