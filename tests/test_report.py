"""report.py's sample-efficiency column and random-policy floor, on hand-made histories."""

from __future__ import annotations

import json
from pathlib import Path

import report


def _evals(points):
    return [{"env_steps": s, "success_rate": g, "success_rate_sampled": p} for s, g, p in points]


def _finished_runs(runs: Path, finals: dict[str, float]) -> None:
    """One finished block run per label, its held-out success 0 at the start and ``final`` at 50k."""
    for label, final in finals.items():
        d = runs / "TAC-BlockTumble-v1" / label / "seed0"
        d.mkdir(parents=True)
        (d / "eval.json").write_text(json.dumps(_evals([(0, 0.0, 0.0), (50_000, final, final)])))
        (d / "state.json").write_text(json.dumps({"finished": True}))


def test_steps_to_threshold_is_where_the_mean_over_seeds_first_reaches_it():
    seeds = [_evals([(0, 0.0, 0.2), (10_000, 0.6, 0.8), (20_000, 1.0, 1.0)]),
             _evals([(0, 0.0, 0.0), (10_000, 0.8, 0.8), (20_000, 0.6, 1.0)])]
    assert report.steps_to(seeds, 0.8) == 20_000  # greedy means 0.0, 0.7, 0.8
    assert report.steps_to(seeds, 0.8, "success_rate_sampled") == 10_000  # sampled 0.1, 0.8, 1.0
    assert report.steps_to(seeds, 0.95) is None  # never: "not within budget"
    steps, mean, std = report.mean_curve(seeds)
    assert steps.tolist() == [0, 10_000, 20_000] and mean.tolist() == [0.0, 0.7, 0.8] and abs(std[1] - 0.1) < 1e-9


def test_random_rows_and_not_above_random_marks(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual": 0.2, "tac_keypoints_axes": 0.9})
    rnd = tmp_path / "random" / "TAC-BlockTumble-v1"
    rnd.mkdir(parents=True)
    for method, rate in (("tac_manual", 0.4), ("tac_keypoints_axes", 0.2667)):
        (rnd / f"{method}.json").write_text(json.dumps({"env_id": "TAC-BlockTumble-v1", "method": method, "success_rate": rate,
                                                        "results": [{}] * 15}))
    summary = report.main(report.Args(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None,
                                      random_dir=tmp_path / "random", keep_committed=False))
    block = summary["TAC-BlockTumble-v1"]
    assert block["random_tac_manual"] == {"mean": 0.4, "episodes": 15}
    assert block["tac_keypoints_axes"]["steps_to_0.8"] == 50_000 and block["tac_manual"]["steps_to_0.8"] is None
    text = (tmp_path / "out" / "table.md").read_text()
    assert "| TAC-BlockTumble-v1 | tac_manual | 0.200 (0.000) (not above random) |" in text
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | 0.900 (0.000) | 1 |" in text
    assert "| TAC-BlockTumble-v1 | random_tac_manual | 0.400 |" in text
    assert "| not within budget / not within budget |" in text and "| 50k / 50k |" in text
    assert (tmp_path / "out" / "curves_TAC-BlockTumble-v1.png").stat().st_size > 1000


def test_headline_table_puts_each_method_beside_its_floor_and_earlier_runs(tmp_path):
    runs = tmp_path / "runs"
    _finished_runs(runs, {"tac_manual": 0.6, "tac_manual+minibatch4": 0.4, "tac_keypoints_axes-init-demos": 0.95})
    rnd = tmp_path / "random" / "TAC-BlockTumble-v1"
    rnd.mkdir(parents=True)
    (rnd / "tac_manual.json").write_text(json.dumps({"env_id": "TAC-BlockTumble-v1", "method": "tac_manual", "success_rate": 0.2,
                                                    "results": [{}] * 15}))
    report.main(report.Args(run_dir=[runs], out=tmp_path / "out", sampled_dir=None, clone_dir=None, random_dir=tmp_path / "random",
                            keep_committed=False))
    text = (tmp_path / "out" / "headline.md").read_text()
    assert "| TAC-BlockTumble-v1 | tac_manual | 0.600 / 0.600 (1) | not within budget | 0.200 | 0.400 / 0.400 (1) | – | 0.96 (0.03) |" in text
    assert "| TAC-BlockTumble-v1 | tac_keypoints_axes | no finished run | – | – | – | 0.950 / 0.950 (1) | 0.932 (0.04) |" in text
    assert len(text.strip().splitlines()) == 2 + 12  # header, rule, 3 tasks x 4 methods


def test_default_evaluation_interval():
    import train_ppo

    assert train_ppo.default_eval_every(500_000) == 50_000 and train_ppo.default_eval_every(1_000_000) == 100_000
    assert train_ppo.default_eval_every(100_000) == 25_000  # a button run: 4 evaluations, not 10
