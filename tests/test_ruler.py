"""The ruler (covermove.ruler): what every gap is measured against, its cache, and who asks it.

The worked optimum of docs/model.md §1 (M1 with 2 robots at z = 25: J = 86.0) is the independent expectation: a
cached entry that says otherwise is detected, whatever the way it was tampered with.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import covermove
from covermove import ruler
from covermove.compare import compare
from covermove.errors import CovermoveError
from covermove.route.scenario import load_scenario
from covermove.solvers import solve

M1_TWO_ROBOTS = 86.0  # docs/model.md §1, the worked check


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A cache of this test's own."""
    monkeypatch.setenv("COVERMOVE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache" / "references"


def no_solving(monkeypatch):
    """Make any solve fail: what the ruler then returns came from its cache."""

    def refuse(*args, **kwargs):
        raise AssertionError("the ruler solved although its cache holds the reference")

    monkeypatch.setattr("covermove.solvers.solve", refuse)


def test_gaps_are_measured_one_way():
    assert ruler.gap(110.0, 100.0) == pytest.approx(0.10)
    assert ruler.gap(90.0, -100.0) == pytest.approx(1.9)  # |reference| below
    assert ruler.gap(None, 100.0) is None and ruler.gap(100.0, 0.0) is None
    reference = ruler.Reference("groups", 200.0)
    assert not reference.certified and reference.gap(210.0) == pytest.approx(0.05)
    assert ruler.Reference("exact", 1.0).certified
    with pytest.raises(CovermoveError, match="a reference is"):
        ruler.Reference.from_json({"method": "exact", "cost": float("nan")})


def test_the_optimum_where_it_is_quick_else_the_next_reference_said_in_one_line(cache):
    method, note = ruler.choose(load_scenario("M1", n_robots=2), 11, budget_seconds=30.0)
    assert method == "exact" and note.startswith("the exact optimum at 11 placement(s)")
    method, note = ruler.choose(load_scenario("M2", n_robots=4), 36, budget_seconds=30.0)
    assert method in ("groups", "baseline") and "the exact optimum would take about" in note
    method, note = ruler.choose(load_scenario("M1", n_robots=40), 11, budget_seconds=30.0)
    assert method in ("groups", "baseline") and "more than 30 s" in note
    assert ruler.describe("baseline") == "the baseline (not the optimum)"
    assert ruler.describe("exact") == "the certified optimum"
    with pytest.raises(CovermoveError, match="reference must be auto or one of exact, groups, baseline"):
        ruler.references(load_scenario("M1"), [[25.0]], method="optimum")


def test_a_reference_is_the_replayed_optimum_and_is_cached_with_its_plan(cache, monkeypatch):
    scenario = load_scenario("M1", n_robots=2)
    first = ruler.reference(scenario, [25.0])
    assert first == ruler.Reference("exact", pytest.approx(M1_TWO_ROBOTS))
    (entry,) = cache.glob("*.json")
    body = json.loads(entry.read_text())["body"]
    assert body["key"]["covermove"] == covermove.__version__ and body["key"]["at"] == [25.0]
    assert len(body["speeds"]) == 24  # the worked optimum's 24 steps
    no_solving(monkeypatch)
    assert ruler.reference(scenario, [25.0]) == first  # from the cache


@pytest.mark.parametrize(
    "tamper",
    ["cost", "cost and digest", "plan", "version", "garbage"],
)
def test_a_tampered_or_stale_cache_entry_is_never_the_ruler(cache, tamper):
    """A cached optimum of 1.0 for M1 with 2 robots (true 86) is detected however it was written."""
    scenario = load_scenario("M1", n_robots=2)
    ruler.reference(scenario, [25.0])
    (entry,) = cache.glob("*.json")
    data = json.loads(entry.read_text())
    body = data["body"]
    if tamper == "cost":
        body["cost"] = 1.0
    elif tamper == "cost and digest":  # a consistent digest: the replay of the plan still says 86
        body["cost"] = 1.0
        data["digest"] = ruler._digest(body)
    elif tamper == "plan":  # a plan that is not a crossing
        body["speeds"] = body["speeds"][:3]
        data["digest"] = ruler._digest(body)
    elif tamper == "version":
        body["key"]["covermove"] = "0.0.1"
        data["digest"] = ruler._digest(body)
    if tamper == "garbage":
        entry.write_text("{not json")
    else:
        entry.write_text(json.dumps(data))
    again = ruler.reference(scenario, [25.0])
    assert again.cost == pytest.approx(M1_TWO_ROBOTS)


def test_an_edited_scenario_never_reuses_a_reference(cache):
    scenario = load_scenario("M1", n_robots=2)
    ruler.reference(scenario, [25.0])
    harder = scenario.with_overrides(time_penalty=2.0)
    assert ruler.reference(harder, [25.0]).cost > M1_TWO_ROBOTS + 20  # 24 steps of two robots cost more
    assert len(list(cache.glob("*.json"))) == 2


def test_a_solve_of_the_ruler_is_remembered_and_one_of_another_lattice_is_not(cache, monkeypatch):
    scenario = load_scenario("M1", n_robots=2)
    ruler.remember(solve(scenario, "exact", adversary_positions=[24.0]))
    ruler.remember(solve(scenario, "exact", adversary_positions=[26.0], speed_levels=6), {"speed_levels": 6})
    ruler.remember(solve(scenario, "baseline", adversary_positions=[27.0]))  # a reference of its own method
    assert len(list(cache.glob("*.json"))) == 2
    no_solving(monkeypatch)
    assert ruler.reference(scenario, [24.0]).method == "exact"
    assert ruler.references(scenario, [[27.0]], method="baseline")[0].method == "baseline"


def test_compare_measures_every_method_against_the_ruler_even_without_the_exact_row(cache, tmp_path):
    rows = compare(["M1"], ["baseline", "full-speed"], out=tmp_path / "cmp", n_robots=2, figures=False)
    for row in rows:
        assert row["reference"] == {"method": "exact", "cost": pytest.approx(M1_TWO_ROBOTS)}
        assert row["gap_to_reference"] == pytest.approx((row["cost"] - M1_TWO_ROBOTS) / M1_TWO_ROBOTS)
    table = (tmp_path / "cmp" / "costs.md").read_text()
    assert "above the optimum" in table and "| M1 | 2 | full-speed |" in table


def test_a_shipped_run_is_measured_by_the_ruler_not_by_its_own_references(cache, tmp_path, monkeypatch):
    """reproduce --quick evaluates a shipped run against this covermove's references: doubling the references in
    the run's own references.json changes nothing."""
    from covermove.reproduction import jobs as jobs_module
    from covermove.reproduction.protocol import Job

    shipped = tmp_path / "shipped"
    source = jobs_module.shipped_runs() / "M1-dppo-seed0"
    for name in ("M1-dppo-seed0", "M1-dppo-seed1"):
        shutil.copytree(source, shipped / name)
    doubled = shipped / "M1-dppo-seed1" / "references.json"
    data = json.loads(doubled.read_text())
    for entries in data["references"].values():
        for entry in entries:
            entry["cost"] *= 2
    doubled.write_text(json.dumps(data))
    monkeypatch.setattr(jobs_module, "shipped_runs", lambda: shipped)
    gaps = []
    for name in ("M1-dppo-seed0", "M1-dppo-seed1"):
        job = Job(name, "D-PPO", "M1", "M1", 3, shipped=name)
        record = jobs_module.run_job(job.to_json(), str(tmp_path / "out"))
        assert "refused" not in record and "failed" not in record, record
        gaps.append(record["mean_gap_over_placements"])
    assert gaps[0] == gaps[1] and 0 <= gaps[0] < 0.1


def test_training_references_come_from_the_ruler_and_are_validated_on_resume(cache, tiny, tmp_path):
    torch = pytest.importorskip("torch")  # noqa: F841
    from covermove.learning.config import TrainConfig
    from covermove.learning.runs import read_references
    from covermove.learning.trainer import Trainer

    config = TrainConfig(scenario=str(tiny), n_robots=2, algo="dppo", total_steps=32 * 8, num_envs=32,
                         rollout_steps=8, torch_threads=1)  # fmt: skip
    Trainer(config, tmp_path / "run", log=lambda line: None).train(progress_bar=False)
    scenario = load_scenario(tiny, n_robots=2)
    placements, references = read_references(tmp_path / "run", scenario, (2,))
    expected = ruler.references(scenario, placements)
    assert references[2] == expected and all(r.certified for r in expected)
    assert np.array_equal(placements, np.array([[float(z)] for z in scenario.adversaries[0].positions]))
