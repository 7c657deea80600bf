"""The command lines of the training and report scripts: Literal choices that name a bad value
and what is allowed, task presets as defaults, subcommands, one-line help texts."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import tyro

import bench_training
import evaluate_random
import ppo_gradient_check
import pretrain_bc
import report
import run_experiments
import ship
import train_ppo

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ("train_ppo", "report", "run_experiments", "evaluate_random", "bench_training", "ppo_gradient_check", "pretrain_bc", "ship",
           "bc_feature_probe", "run_archive", "keypoint_occlusion")


@pytest.mark.parametrize("name", SCRIPTS)
def test_help_texts_are_one_line(name):
    """Every argument's help (the string under its field) and every command's description is
    one line: measured numbers and explanations belong in docs/experiments.md."""
    tree = ast.parse((ROOT / "baselines" / f"{name}.py").read_text())
    classes = [n for n in tree.body if isinstance(n, ast.ClassDef) and any(isinstance(s, ast.AnnAssign) for s in n.body)]
    assert classes
    for cls in classes:
        doc = ast.get_docstring(cls)
        assert doc and "\n" not in doc, f"{name}.{cls.name}: a one-line description"
        for stmt, after in zip(cls.body, cls.body[1:]):
            if isinstance(stmt, ast.AnnAssign) and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                assert "\n" not in after.value.value, f"{name}.{cls.name}.{stmt.target.id}: {after.value.value!r}"


@pytest.mark.parametrize("parse", [lambda a: train_ppo.cli(a), lambda a: pretrain_bc.cli(a), lambda a: ship.cli(a),
                                   *(lambda a, m=m: tyro.cli(m.Args, args=a) for m in (report, run_experiments, evaluate_random,
                                                                                       bench_training, ppo_gradient_check))])
def test_every_command_has_help(parse, capsys):
    with pytest.raises(SystemExit) as e:
        parse(["--help"])
    assert e.value.code == 0 and "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("module, argv, bad", [
    (run_experiments, ["--env-ids", "TAC-ButtonPress-v1", "TAC-Juggle-v1"], "TAC-Juggle-v1"),
    (run_experiments, ["--methods", "sac"], "sac"),
    (evaluate_random, ["--methods", "tac_manual", "ppo"], "ppo"),
    (bench_training, ["--env-ids", "button"], "button"),
    (ppo_gradient_check, ["--method", "tac"], "tac"),
])
def test_a_bad_choice_names_the_value_and_what_is_allowed(module, argv, bad, capsys):
    with pytest.raises(SystemExit) as e:
        tyro.cli(module.Args, args=argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"invalid choice '{bad}'" in err and "Expected one of" in err
    assert "TAC-ButtonPress-v1" in err or "tac_manual" in err


def test_python_callers_get_the_same_check():
    with pytest.raises(ValueError, match=r"methods='ppo': allowed \['ee_space', 'tac_manual', 'tac_keypoints', 'tac_keypoints_axes'\]"):
        evaluate_random.main(evaluate_random.Args(methods=["tac_manual", "ppo"]))
    with pytest.raises(ValueError, match=r"env_ids='button': allowed \['TAC-ButtonPress-v1'"):
        bench_training.main(bench_training.Args(env_ids=["button"]))
    with pytest.raises(ValueError, match=r"sim_backend='cuda': allowed \['physx_cpu', 'physx_cuda'\]"):
        train_ppo.main(train_ppo.Args.for_task(sim_backend="cuda"))
    with pytest.raises(ValueError, match=r"unknown env id 'TAC-Juggle-v1'; allowed \['TAC-ButtonPress-v1'"):
        pretrain_bc.Args(env_id="TAC-Juggle-v1")
    with pytest.raises(ValueError, match=r"env_id='TAC-Juggle-v1': allowed \['TAC-ButtonPress-v1'"):
        ppo_gradient_check.main(ppo_gradient_check.Args(env_id="TAC-Juggle-v1"))


def test_pretrain_bc_defaults_are_the_named_tasks_presets():
    assert pretrain_bc.cli([]).priority_levels == 2  # the door, its default task
    assert pretrain_bc.cli(["--env-id", "TAC-ButtonPress-v1"]).priority_levels == 1
    assert pretrain_bc.cli(["--env-id", "TAC-ButtonPress-v1", "--priority-levels", "2"]).priority_levels == 2


def test_ship_subcommands_and_the_kind_flag_before_them(capsys):
    assert ship.cli(["policy", "--run", "r"]) == ship.Policy(run=Path("r"))
    assert ship.cli(["--kind", "policy", "--run", "r", "--name", "single"]) == ship.Policy(run=Path("r"), name="single")
    assert ship.cli(["--run", "r", "--kind=keypoint-net", "--policy", "p.zip"]) == ship.KeypointNet(run=Path("r"), policy=Path("p.zip"))
    assert ship.cli(["clone", "--checkpoint", "c.zip", "--name", "n"]) == ship.Clone(checkpoint=Path("c.zip"), name="n")
    with pytest.raises(SystemExit):
        ship.cli(["keypoint-net", "--run", "r"])  # its frozen policy is required
    assert "--policy" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ship.cli(["--kind", "policies", "--run", "r"])
    err = capsys.readouterr().err
    assert "policies" in err and "policy, clone, keypoint-net" in err


def test_bench_reinforce_takes_another_policy_per_case_as_pairs():
    import bench_reinforce

    args = tyro.cli(bench_reinforce.Args, args=["--cases", "door_config_a", "--policy", "door_config_a", "p.zip"])
    assert args.policy == {"door_config_a": Path("p.zip")}
    assert bench_reinforce.trainer_args(args, "door_config_a").policy == Path("p.zip")
    assert bench_reinforce.trainer_args(args, "block").policy != Path("p.zip")
