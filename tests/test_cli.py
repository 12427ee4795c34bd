"""`jaxcl score TRAJ.npz`: output formats and one-line errors with non-zero exits; `--backend`."""

import csv
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxcl.cli import main
from jaxcl.metrics import coordination_complexity


@pytest.fixture
def traj(tmp_path):
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1, 1, (4, 6, 3, 2)).astype(np.float32)
    alive = rng.random((4, 6, 3)) < 0.9
    path = tmp_path / "traj.npz"
    np.savez(path, positions=pos, alive=alive, n_goals=2, local_ratio=0.5)
    return path, pos, alive


def test_score_json_matches_library(traj, capsys):
    path, pos, alive = traj
    assert main(["score", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    want = coordination_complexity(pos, alive, n_goals=2, local_ratio=0.5)
    assert len(out["episodes"]) == 4
    np.testing.assert_allclose([e["combined"] for e in out["episodes"]], want.combined, rtol=1e-6)
    assert out["mean"]["entropy"] == pytest.approx(float(np.mean(want.entropy)), rel=1e-6)


def test_flags_override_file_values(traj, capsys):
    path, pos, alive = traj
    assert main(["score", str(path), "--json", "--n-goals", "1", "--local-ratio", "0"]) == 0
    out = json.loads(capsys.readouterr().out)
    # 3 agents, 1 goal, lambda 0 -> O = 2 wherever all three agents appear.
    want = coordination_complexity(pos, alive, n_goals=1, local_ratio=0.0)
    np.testing.assert_allclose([e["goal_overlap"] for e in out["episodes"]], want.goal_overlap)


def test_table_and_csv(traj, tmp_path, capsys):
    path, *_ = traj
    out_csv = tmp_path / "sub" / "scores.csv"
    assert main(["score", str(path), "--csv", str(out_csv)]) == 0
    text = capsys.readouterr().out
    assert "mean" in text and "H" in text.splitlines()[0]
    rows = list(csv.DictReader(out_csv.open()))
    assert [r["episode"] for r in rows] == ["0", "1", "2", "3"]
    assert set(rows[0]) == {"episode", "entropy", "interference", "goal_overlap", "combined"}


def _write(path, text):
    path.write_text(text)
    return path


def _run(args):
    return subprocess.run(
        [sys.executable, "-m", "jaxcl.cli", *args], capture_output=True, text=True
    )


@pytest.mark.parametrize(
    "make, expect",
    [
        (lambda d: d / "missing.npz", "no such file"),
        (lambda d: _write(d / "x.npz", "not a zip"), "not a .npz archive"),
        (
            lambda d: np.savez(d / "k.npz", alive=np.ones(3, bool)) or d / "k.npz",
            "missing key 'positions'",
        ),
        (
            lambda d: np.savez(d / "p.npz", pos=np.zeros(3)) or d / "p.npz",
            "unknown key 'pos' (did you mean 'positions'?)",
        ),
        (
            lambda d: (
                np.savez(d / "g.npz", positions=np.zeros((1, 2, 2, 2)), local_ratio=0.5)
                or d / "g.npz"
            ),
            "--n-goals",
        ),
        (
            lambda d: (
                np.savez(
                    d / "n.npz", positions=np.full((2, 2, 2, 2), np.nan), n_goals=1, local_ratio=0.5
                )
                or d / "n.npz"
            ),
            "positions: episode 0",
        ),
        (
            lambda d: (
                np.savez(
                    d / "l.npz", positions=np.zeros((2, 2, 2, 2)), n_goals=1, local_ratio=[0.5, 2.0]
                )
                or d / "l.npz"
            ),
            "local_ratio: episode 1",
        ),
    ],
)
def test_errors_are_one_line_and_non_zero(tmp_path, make, expect):
    res = _run(["score", str(make(tmp_path))])
    assert res.returncode != 0
    assert expect in res.stderr
    assert "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


TINY_SUITE = """
name = "tiny-backend"
family = "spread"
[defaults]
max_cycles = 5
[[tasks]]
name = "two"
n_agents = 2
n_landmarks = 2
[[tasks]]
name = "three-one"
n_agents = 3
n_landmarks = 1
[[tasks]]
name = "one-two"
n_agents = 1
n_landmarks = 2
[[tasks]]
name = "four-four"
n_agents = 4
n_landmarks = 4
local_ratio = 0.0
"""


@pytest.mark.parametrize("backend", [None, "jax", "pettingzoo"])
def test_score_suite_backend_flag(tmp_path, capsys, backend):
    suite = _write(tmp_path / "tiny.toml", TINY_SUITE)
    args = ["score", "--suite", str(suite), "--episodes", "2", "--json"]
    assert main(args + ([] if backend is None else ["--backend", backend])) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["backend"] == (backend or "jax")  # jax is the default
    assert sorted(t["name"] for t in out["tasks"]) == ["four-four", "one-two", "three-one", "two"]
    # Goal overlap does not depend on the rollout: (3 - 1) / 1 * (1 - 0.5) = 1.
    three = next(t for t in out["tasks"] if t["name"] == "three-one")
    assert three["goal_overlap"]["mean"] == pytest.approx(1.0)


def test_validate_backend_is_recorded(tmp_path, capsys):
    suite = _write(tmp_path / "tiny.toml", TINY_SUITE)
    out = tmp_path / "val"
    args = ["validate", "--suite", str(suite), "--episodes", "2", "--out", str(out)]
    args += ["--permutations", "50", "--bootstrap", "20", "--backend", "pettingzoo"]
    assert main(args) == 0
    assert "backend pettingzoo" in capsys.readouterr().out
    res = json.loads((out / "validation.json").read_text())
    assert res["backend"] == "pettingzoo"
    assert {r["backend"] for r in res["tasks"]} == {"pettingzoo"}


def test_unknown_backend_is_refused(tmp_path):
    res = _run(["score", "--suite", "spread-validation", "--backend", "gpu"])
    assert res.returncode == 2
    assert "--backend" in res.stderr and "Traceback" not in res.stderr


def _parse(args):
    import tyro

    from jaxcl.cli import SUBCOMMANDS

    return tyro.extras.subcommand_cli_from_dict(SUBCOMMANDS, args=args)


def test_reproduce_size_is_one_choice():
    from jaxcl.reproduce import FULL, QUICK, SIZES

    assert _parse(["reproduce"]).size == "quick"  # the default
    assert _parse(["reproduce", "--size", "full"]).size == "full"
    assert SIZES == {"quick": QUICK, "full": FULL}
    for old in ("--full", "--quick"):  # the two booleans are gone
        with pytest.raises(SystemExit):
            _parse(["reproduce", old])


def _defaults(cls) -> dict:
    return {f.name: f.default for f in dataclasses.fields(cls)}


def test_the_commands_default_to_the_curriculum_protocol():
    # One protocol, its defaults declared once: every flag of `jaxcl curriculum` that is a
    # protocol field defaults to the protocol's value, and so do `jaxcl train`'s per-run fields
    # and TrainConfig's (read from the dataclasses, not restated here).
    from jaxcl.cli import Curriculum, Train
    from jaxcl.curriculum import CurriculumProtocol, SchedulerConfig
    from jaxcl.training import TrainConfig

    protocol = _defaults(CurriculumProtocol)
    curriculum = _defaults(Curriculum)
    shared = protocol.keys() & curriculum.keys()
    assert shared == set(protocol)  # every field has a flag (--executor print spells each out)
    assert {k: curriculum[k] for k in shared} == {k: protocol[k] for k in shared}
    per_run = (
        "eval_every",
        "eval_episodes",
        "checkpoint_every",
        "checkpoint_minutes",
        "max_to_keep",
    )
    for cls in (Train, TrainConfig):
        assert {k: _defaults(cls)[k] for k in per_run} == {k: protocol[k] for k in per_run}
    # The advance rule's defaults are the scheduler's own.
    assert CurriculumProtocol().scheduler() == SchedulerConfig()
    # `jaxcl curriculum` without flags runs the default protocol; a flag reaches its field.
    assert _parse(["curriculum"]).protocol() == CurriculumProtocol()
    cmd = _parse(["curriculum", "--timeout", "7", "--threshold", "0.5", "--budget-steps", "99"])
    assert cmd.protocol() == CurriculumProtocol(timeout=7, threshold=0.5, budget_steps=99)


def test_train_and_curriculum_take_the_same_learner_flags():
    # One declaration (cli_args.LearnerFlags) serves both commands; a flag given reaches the
    # resolved MADDPGConfig, and a flag left out adds no override (so a run saved before the
    # flag existed resumes with the same config).
    from jaxcl.cli_args import LearnerFlags

    flags = ["--gamma", "0.99", "--noise-std-start", "0.3", "--noise-std-end", "0.3",
             "--actor-lr", "1e-4", "--hidden", "32", "16"]  # fmt: skip
    want = {"gamma": 0.99, "noise_std_start": 0.3, "noise_std_end": 0.3, "actor_lr": 1e-4,
            "hidden": (32, 16)}  # fmt: skip
    train = _parse(["train", "--task", "spread-n2-m2-lr0.5", "--episodes", "9", *flags])
    curriculum = _parse(["curriculum", *flags])
    assert train.maddpg == curriculum.maddpg == LearnerFlags(**want)
    assert train.learner == curriculum.learner == "maddpg"
    resolved = train.config().resolve().maddpg
    assert {k: getattr(resolved, k) for k in want} == want
    assert dict(curriculum.comparison().maddpg) == want
    plain = _parse(["train", "--task", "spread-n2-m2-lr0.5", "--episodes", "9"]).config()
    assert plain.maddpg == ()


def test_n_goals_is_an_integer():
    assert _parse(["score", "t.npz", "--n-goals", "2"]).n_goals == 2
    with pytest.raises(SystemExit):
        _parse(["score", "t.npz", "--n-goals", "1.5"])


def test_help_says_what_the_tool_does_and_shows_examples():
    res = subprocess.run(
        [sys.executable, "-m", "jaxcl.cli", "--help"],
        capture_output=True,
        text=True,
        env={**os.environ, "COLUMNS": "100"},
    )
    assert res.returncode == 0
    assert "measure how hard a multi-agent coordination task is" in res.stdout
    for cmd in ("score", "validate", "reproduce", "train", "curriculum"):
        assert f"Example: jaxcl {cmd} " in res.stdout


def test_help_does_not_import_jax_or_the_envs():
    # A fresh interpreter: `jaxcl --help` and each command's --help read only the CLI's own
    # module and the preset table, not JAX, Flax or the environment packages.
    code = (
        "import sys\n"
        "from jaxcl.cli import main\n"
        "for args in ([], ['score'], ['validate'], ['train'], ['curriculum'], ['evaluate'],\n"
        "             ['reproduce']):\n"
        "    try:\n"
        "        main([*args, '--help'])\n"
        "    except SystemExit as e:\n"
        "        assert e.code == 0, (args, e.code)\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in\n"
        "               ('jax', 'flax', 'optax', 'pettingzoo', 'mpe2'))\n"
        "print('HEAVY', heavy)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "HEAVY []"


def _help(*args):
    res = subprocess.run(
        [sys.executable, "-m", "jaxcl.cli", *args, "--help"],
        capture_output=True,
        text=True,
        env={**os.environ, "COLUMNS": "100"},
    )
    assert res.returncode == 0, res.stderr
    return res.stdout


@pytest.mark.parametrize(
    "cmd", ["score", "validate", "reproduce", "train", "curriculum", "evaluate"]
)
def test_help_shows_no_parser_leftovers(cmd):
    # tyro shows an optional field as `{None}|TYPE` with `(default: None)`; each says in words
    # what its value looks like and what leaving it out means.
    text = _help(cmd)
    assert "{None}" not in text and "None," not in text and "(default: None)" not in text, text
    import ast
    import inspect
    import textwrap

    from jaxcl.cli import SUBCOMMANDS

    cls = SUBCOMMANDS[cmd]
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    for field, doc in zip(body, body[1:], strict=False):  # a field, then its docstring
        if isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr):
            # tyro keeps a multi-line field docstring's line breaks as hard breaks in --help.
            assert "\n" not in doc.value.value, (cmd, field.target.id)
    # tyro starts a new line at a docstring line that does not start with a letter (a flag, a
    # number, a bracket): the description must not break in the middle of a sentence.
    for line in cls.__doc__.splitlines()[1:]:
        assert not line.strip() or line.strip()[0].isalpha(), (cmd, line)


def test_optional_flags_read_as_values_and_defaults():
    assert "--hidden INT [INT ...]" in _help("train")
    assert "(default: the task's agent count)" in _help("train")
    score = _help("score")
    assert "[TRAJ]" in score and "--suite NAME|PATH" in score
    assert "--step INT" in _help("evaluate") and "(default: the newest)" in _help("evaluate")


def test_reproduce_full_says_one_duration():
    # It said "hours" in the --size help and "days" in the description.
    from jaxcl.cli import Reproduce

    text = " ".join(_help("reproduce").split())
    assert "hours" not in text and "days" not in text
    assert text.count("about a day") == 2  # the description and the --size help
    assert "pipeline check" in Reproduce.__doc__


@pytest.mark.parametrize(
    ("args", "hint"),
    [
        (
            ["train", "--task", "t", "--episode", "5"],
            "did you mean --episodes? see jaxcl train --help",
        ),
        (["curriculum", "--budget-step", "9"], "did you mean --budget-steps?"),
        (["train", "--task", "t", "--no-resum"], "did you mean --no-resume?"),
        (["curriculm"], "did you mean curriculum? see jaxcl --help"),
        (["score", "--zzz", "1"], "(see jaxcl score --help)"),
    ],
)
def test_a_mistyped_flag_gets_one_line_with_the_nearest_flag(args, hint, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Unrecognized options" in err, err
    assert hint in err


def test_jobs_on_the_jax_backend_is_refused_not_ignored(tmp_path, capsys):
    # A spread pool's seeds share one jitted program there: --jobs did nothing, silently.
    out = tmp_path / "c"
    assert main(["curriculum", "--jobs", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("jaxcl: error: --jobs 2:")
    assert "--backend pettingzoo" in err and not out.exists()  # refused before any work


def test_validate_text_labels_the_agent_count_row(tmp_path, capsys):
    # The JSON keeps the metric key "parameter"; the table a user reads says what it is.
    suite = _write(tmp_path / "tiny.toml", TINY_SUITE)
    out = tmp_path / "val"
    args = ["validate", "--suite", str(suite), "--episodes", "2", "--out", str(out)]
    assert main([*args, "--permutations", "50", "--bootstrap", "20"]) == 0
    text = capsys.readouterr().out
    assert any(ln.strip().startswith("agent count (baseline)") for ln in text.splitlines()), text
    assert not any(ln.strip().startswith("parameter") for ln in text.splitlines())
    res = json.loads((out / "validation.json").read_text())
    assert [r["metric"] for r in res["rows"]] == [
        "combined",
        "entropy",
        "interference",
        "parameter",
    ]


# --------------------------------------------------------------- --policy (policy-conditioned)

#: Same N = 3 with 1, 2 and 3 landmarks, and a 2/2 task: under random H and I are one function of
#: N (common random numbers), under a goal-directed policy they follow the landmarks.
POLICY_SUITE = """
name = "tiny-policy"
family = "spread"
[defaults]
max_cycles = 12
[[tasks]]
name = "n2-m2"
n_agents = 2
n_landmarks = 2
[[tasks]]
name = "n3-m1"
n_agents = 3
n_landmarks = 1
[[tasks]]
name = "n3-m2"
n_agents = 3
n_landmarks = 2
[[tasks]]
name = "n3-m3"
n_agents = 3
n_landmarks = 3
"""


def _score_json(capsys, *args):
    assert main(["score", "--episodes", "4", "--json", *args]) == 0
    out = json.loads(capsys.readouterr().out)
    return out, {t["name"]: t for t in out["tasks"]}


def test_score_policy_random_is_the_default_exactly(tmp_path, capsys):
    suite = str(_write(tmp_path / "p.toml", POLICY_SUITE))
    default, _ = _score_json(capsys, "--suite", suite)
    named, _ = _score_json(capsys, "--suite", suite, "--policy", "random")
    assert default == named and default["policy"] == "random"
    for t in default["tasks"]:  # the random policy's own outcome is the random one
        assert (t["policy_return"], t["policy_success"]) == (
            t["random_return"],
            t["random_success"],
        )


def test_score_policy_assignment_scores_its_trajectories(tmp_path, capsys):
    suite = str(_write(tmp_path / "p.toml", POLICY_SUITE))
    _, rand = _score_json(capsys, "--suite", suite)
    out, assign = _score_json(capsys, "--suite", suite, "--policy", "assignment")
    assert out["policy"] == "assignment"
    hi = {name: (t["entropy"]["mean"], t["interference"]["mean"]) for name, t in assign.items()}
    # Random: the N = 3 tasks share H and I exactly; assignment: all three differ.
    assert (
        len(
            {
                (rand[n]["entropy"]["mean"], rand[n]["interference"]["mean"])
                for n in hi
                if n[1] == "3"
            }
        )
        == 1
    )
    assert len({hi[n] for n in hi if n[1] == "3"}) == 3
    assert all(hi[n] != (rand[n]["entropy"]["mean"], rand[n]["interference"]["mean"]) for n in hi)
    for name, t in assign.items():
        # O does not depend on the rollout; the random_* fields stay the random policy's.
        assert t["goal_overlap"] == rand[name]["goal_overlap"]
        assert (t["random_return"], t["random_success"]) == (
            rand[name]["random_return"],
            rand[name]["random_success"],
        )
        assert t["policy_return"] > t["random_return"]  # the controller beats random
    # The text heading and the CSV name the policy.
    csv_path = tmp_path / "a.csv"
    args = ["score", "--suite", suite, "--episodes", "4", "--policy", "assignment"]
    assert main([*args, "--csv", str(csv_path)]) == 0
    assert "episodes of policy assignment per task" in capsys.readouterr().out.splitlines()[0]
    rows = list(csv.DictReader(csv_path.open()))
    assert {r["policy"] for r in rows} == {"assignment"} and "policy_return" in rows[0]


def test_policy_errors_are_one_line(tmp_path, capsys):
    suite = str(_write(tmp_path / "p.toml", POLICY_SUITE))
    mw = str(Path(__file__).parent / "training" / "tiny.toml")  # spread and MultiWalker tasks
    cases = [
        (["score", "--suite", mw, "--policy", "assignment"], "exist only for Simple Spread"),
        (["score", "--suite", suite, "--policy", "best"], "--policy: expected one of"),
        (["score", "--suite", suite, "--policy", "braking", "--backend", "pettingzoo"],
         "use --backend jax"),
        (["score", "--suite", suite, "--policy", "greedy", "--step", "3"], "--step: goes with"),
        (["validate", "--suite", mw, "--policy", "greedy", "--out", str(tmp_path / "v")],
         "'tiny-mw2' is a multiwalker task"),
    ]  # fmt: skip
    for args, expect in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err
        assert expect in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "v").exists()  # refused before anything was written


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A tiny trained run on the 2/2 task (host loop, 4 episodes): n_max = l_max = 2."""
    from jaxcl.training import train

    from .training.helpers import tiny_config

    out = tmp_path_factory.mktemp("policy") / "run"
    train(tiny_config(out, episodes=4, eval_every=0, checkpoint_every=2))
    return out


#: Tasks that fit the tiny run's 2 agent and 2 landmark slots (validate needs four).
FIT_SUITE = """
name = "tiny-fit"
family = "spread"
[defaults]
max_cycles = 12
""" + "".join(
    f'[[tasks]]\nname = "n{n}-m{m}"\nn_agents = {n}\nn_landmarks = {m}\n'
    for n, m in ((2, 2), (2, 1), (1, 2), (1, 1))
)


def test_a_run_folder_is_scored_with_its_deterministic_actors(
    tiny_run, tmp_path, capsys, monkeypatch
):
    from jaxcl.evaluation import actor_episodes, load_policy
    from jaxcl.tasks import SpreadTask

    suite = _write(tmp_path / "fit.toml", FIT_SUITE)
    out, tasks = _score_json(capsys, "--suite", str(suite), "--policy", str(tiny_run))
    assert out["policy"] == f"run:{tiny_run}"
    # The run's actors on the same episode keys as jaxcl evaluate: the same returns.
    pol = load_policy(tiny_run)
    stats = actor_episodes(
        pol.maddpg, pol.actor_params, [SpreadTask("n2-m2", 2, 2, max_cycles=12)], 4, 0, pol.l_max
    )
    assert tasks["n2-m2"]["policy_return"] == pytest.approx(
        float(stats.agent_return.mean()), abs=1e-5
    )
    # --step picks another checkpoint (another policy).
    step2, _ = _score_json(capsys, "--suite", str(suite), "--policy", str(tiny_run), "--step", "2")
    assert step2["tasks"] != out["tasks"]
    # A folder below the working directory is named relative to it (no machine path in JSON).
    monkeypatch.chdir(tiny_run.parent)
    rel, _ = _score_json(capsys, "--suite", str(suite), "--policy", str(tiny_run))
    assert rel["policy"] == "run:run" and rel["tasks"] == out["tasks"]
    monkeypatch.undo()
    # validate records the policy in its JSON and its text.
    val = tmp_path / "val"
    args = ["validate", "--suite", str(suite), "--episodes", "4", "--out", str(val)]
    assert (
        main([*args, "--permutations", "20", "--bootstrap", "10", "--policy", str(tiny_run)]) == 0
    )
    assert f"policy run:{tiny_run}" in capsys.readouterr().out
    res = json.loads((val / "validation.json").read_text())
    assert res["policy"] == f"run:{tiny_run}"
    assert f"trajectories of policy run:{tiny_run}" in (val / "validation.md").read_text()


def test_a_task_that_does_not_fit_the_runs_slots_is_named(tiny_run, tmp_path, capsys):
    suite = str(_write(tmp_path / "p.toml", POLICY_SUITE))
    assert main(["score", "--suite", suite, "--policy", str(tiny_run)]) == 2
    err = capsys.readouterr().err
    assert "task 'n3-m1' needs 3 agent / 1 landmark slots" in err
    assert "has 2 / 2 (n_max / l_max)" in err and len(err.strip().splitlines()) == 1
