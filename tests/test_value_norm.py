"""Value normalisation: its running statistics by hand, the returns the critic learns, the checkpoint, the setting."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from covermove.cli import main  # noqa: E402
from covermove.errors import CovermoveError  # noqa: E402
from covermove.learning.config import TrainConfig  # noqa: E402
from covermove.learning.trainer import Trainer  # noqa: E402
from covermove.learning.value_norm import ValueNorm  # noqa: E402


def shared(tiny: Path, **overrides) -> TrainConfig:
    settings = dict(scenario=str(tiny), policy="shared", n_robots=(2, 3), num_envs=32, rollout_steps=16,
                    total_steps=32 * 16 * 4, eval_every=2, checkpoint_seconds=1e9, torch_threads=1, seed=5,
                    value_norm=True)  # fmt: skip
    settings.update(overrides)
    return TrainConfig(**settings)


def test_the_statistics_are_the_debiased_running_averages():
    norm = ValueNorm(beta=0.9)
    assert norm.stats() == (0.0, 1.0)
    norm.update(torch.tensor([1.0, 2.0, 3.0]))
    # One update: exactly that batch's mean and (population) variance.
    assert norm.stats() == pytest.approx((2.0, math.sqrt(2 / 3)))
    norm.update(torch.tensor([[5.0, 7.0]]))
    # Weights (1 − β)·β for the first batch, (1 − β) for the second, over their sum.
    w1, w2 = 0.1 * 0.9, 0.1
    mean = (w1 * 2.0 + w2 * 6.0) / (w1 + w2)
    square = (w1 * 14 / 3 + w2 * 37.0) / (w1 + w2)
    assert norm.stats() == pytest.approx((mean, math.sqrt(square - mean**2)))
    x = torch.tensor([-3.0, 0.5, 40.0])
    assert torch.allclose(norm.denormalize(norm.normalize(x)), x)
    assert torch.allclose(norm.normalize(torch.tensor([mean])), torch.zeros(1), atol=1e-6)


def test_equal_returns_do_not_blow_the_scale_up():
    norm = ValueNorm()
    norm.update(torch.full((10,), -7.0))
    assert norm.stats() == pytest.approx((-7.0, 0.1))  # the variance floor, 1e-2


def test_the_critic_learns_normalised_returns_and_gae_uses_denormalised_values(tiny, tmp_path):
    trainer = Trainer(shared(tiny), tmp_path / "run")
    trainer._start_run(progress_bar=False)
    assert trainer.value_norm is not None
    batches, _ = trainer.collect()
    returns = torch.cat([b.ret for b in batches])
    # After the first roll-out the statistics are that roll-out's: its returns are normalised to mean 0, std 1.
    assert float(returns.mean()) == pytest.approx(0.0, abs=1e-5)
    assert float(returns.std(unbiased=False)) == pytest.approx(1.0, abs=1e-4)
    before = ValueNorm()
    before.load_state_dict(trainer.value_norm.state_dict())
    batches, _ = trainer.collect()
    for b in batches:
        # advantage = return − value in the returns' own scale: the values denormalised by the statistics they
        # were computed under, the return by the ones after this roll-out was folded in.
        real_return = trainer.value_norm.denormalize(b.ret)
        assert torch.allclose(b.advantage + before.denormalize(b.value), real_return, atol=1e-4)
    trainer.close()


def test_it_is_off_by_default_and_a_switch(tiny, tmp_path):
    assert TrainConfig().value_norm is False and TrainConfig(policy="shared").value_norm is False
    trainer = Trainer(shared(tiny, value_norm=False), tmp_path / "run")
    assert trainer.value_norm is None
    trainer.close()
    with pytest.raises(CovermoveError, match="value_norm must be true or false"):
        TrainConfig(value_norm="yes")


def test_a_resumed_shared_run_continues_exactly(tiny, tmp_path):
    """Two updates, a checkpoint, then two more: the weights of four straight (the statistics are checkpointed)."""
    flat = {"anneal_lr": False, "entropy_coef_final": 0.01, "random_starts": 0.0}
    Trainer(shared(tiny, **flat), tmp_path / "straight").train(progress_bar=False)
    Trainer(shared(tiny, total_steps=32 * 16 * 2, **flat), tmp_path / "split").train(progress_bar=False)
    Trainer(shared(tiny, **flat), tmp_path / "split", resume=True).train(progress_bar=False)
    a = torch.load(tmp_path / "straight" / "model.pt", weights_only=True)
    b = torch.load(tmp_path / "split" / "model.pt", weights_only=True)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_checkpoint_without_the_statistics_is_one_line(tiny, tmp_path):
    run = tmp_path / "run"
    Trainer(shared(tiny, total_steps=32 * 16), run).train(progress_bar=False)
    state = torch.load(run / "checkpoint.pt", weights_only=False)
    state["value_norm"] = {"mean_sum": float("nan"), "square_sum": 1.0, "weight": 0.1}
    torch.save(state, run / "checkpoint.pt")
    with pytest.raises(CovermoveError, match=r"checkpoint\.pt: value_norm: values must be finite"):
        Trainer(shared(tiny), run, resume=True)


def test_the_flag_takes_on_or_off(tiny, tmp_path, capsys):
    assert main(["train", str(tiny), "--policy", "shared", "--value-norm", "maybe", "--out", str(tmp_path / "x")]) == 2
    assert "--value-norm: expected on or off" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    assert main(["train", "--help"]) == 0
    assert "normalisation) (default off)" in " ".join(capsys.readouterr().out.split())
