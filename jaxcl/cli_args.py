"""The ``jaxcl`` command line as text: parsing, the one-line parse errors, and the checks of
values every command shares (seeds). :mod:`jaxcl.cli` declares the commands and runs them.

tyro prints a parse error as a multi-line box, with its suggestions for a mistyped flag further
down the box; :func:`parse` turns it into one line on stderr, with the nearest known flag or
command when there is one (``--episode`` -> ``did you mean --episodes?``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import io
import re
import sys
from collections.abc import Mapping, Sequence
from typing import Annotated, Any

import tyro

#: Exit status for errors the user can fix (bad input, missing file).
EXIT_USER_ERROR = 2

#: Seeds every command accepts: ``0 <= seed <= 2**32 − 1`` (JAX keys and NumPy seed sequences
#: both take any such value; larger ones overflowed inside JAX with a traceback).
SEED_MAX = 2**32 - 1


def optional(metavar: str, default: str | None = None) -> Any:
    """The tyro marker of a flag whose value may be absent (a ``X | None`` field): ``METAVAR``
    in ``--help`` instead of tyro's ``{None}|TYPE``, and what an absent flag means in words
    instead of ``(default: None)``.

    Args:
        metavar: what the value looks like, e.g. ``"INT"`` or ``"NAME|PATH"``.
        default: what an absent flag means, e.g. ``"the newest"``; None: ``(optional)``.
    """
    hint = "(optional)" if default is None else f"(default: {default})"
    return tyro.conf.arg(metavar=metavar, help_behavior_hint=hint)


def one_line(box: str) -> str:
    """tyro's boxed parse error as one line: the box's first paragraph, borders stripped (a
    terminal gets a box drawn with ``│─``; other streams get ``-`` rules, as under pytest)."""
    lines = []
    for raw in box.splitlines()[1:]:  # the first line is the box's title bar
        line = raw.strip().strip("│╭╮╰╯").strip()
        if not line or set(line) <= set("─-"):
            if lines:
                break
            continue
        lines.append(line)
    text = " ".join(" ".join(lines).split()) or "invalid arguments (see jaxcl --help)"
    # A flag group's own check (a nested dataclass's ValueError) comes as "Error parsing
    # <tyro's name of the group>: <the message>": the message, which names the flag, is enough.
    # A bad value of one flag comes as "Error parsing --flag: ...": that name is kept.
    return re.sub(r"^Error parsing (?!-)\S+: ", "", text)


def flag_names(cls: type) -> list[str]:
    """Every ``--flag`` a command dataclass takes (``--no-x`` for booleans, and ``--help``)."""
    names = ["--help"]
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        names.append(flag)
        if f.type in (bool, "bool"):
            names.append("--no-" + f.name.replace("_", "-"))
    return names


def suggestion(message: str, argv: Sequence[str], commands: Mapping[str, type]) -> str:
    """``message`` with the nearest known flag or command appended, for tyro's ``Unrecognized
    options: X, ...``; any other message is returned as it is."""
    head = "Unrecognized options:"
    if not message.startswith(head):
        return message
    unknown = [t.strip() for t in message[len(head) :].split(",") if t.strip()]
    command = next((a for a in argv if a in commands), None)
    for token in unknown:
        if token.startswith("--") and command is not None:
            choices, where = flag_names(commands[command]), f"jaxcl {command} --help"
        elif not token.startswith("-") and command is None:
            choices, where = list(commands), "jaxcl --help"
        else:
            continue
        close = difflib.get_close_matches(token.split("=")[0], choices, n=1, cutoff=0.6)
        if close:
            return f"{message} (did you mean {close[0]}? see {where})"
        return f"{message} (see {where})"
    return message


def parse(commands: Mapping[str, type], argv: Sequence[str] | None, description: str):
    """Parses the command line into one of ``commands``' dataclasses; a parse error is one line
    on stderr and exit 2 (tyro prints a multi-line box by default), ``--help`` is printed as
    tyro formats it."""
    args = list(sys.argv[1:] if argv is None else argv)
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.extras.subcommand_cli_from_dict(
                dict(commands), prog="jaxcl", description=description, args=args
            )
    except SystemExit as exc:
        if exc.code in (0, None):
            sys.stderr.write(captured.getvalue())
            raise
        message = suggestion(one_line(captured.getvalue()), args, commands)
        print(f"jaxcl: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USER_ERROR) from None


def parse_seeds(text: str) -> tuple[int, ...]:
    """``--seeds 0,1,2`` as a tuple of ints; a ValueError naming the flag otherwise."""
    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise ValueError(f"--seeds: expected comma-separated integers, got {text!r}") from None
    if not seeds:
        raise ValueError(f"--seeds: give at least one seed (e.g. 0,1,2), got {text!r}")
    return seeds


def check_seeds(cmd: Any) -> None:
    """ValueError naming ``--seed``/``--seeds`` when a seed is outside ``[0, SEED_MAX]``."""
    seed = getattr(cmd, "seed", None)  # None: the command's own default
    seeds = [] if seed is None else [("--seed", seed)]
    if isinstance(getattr(cmd, "seeds", None), str):
        seeds += [("--seeds", s) for s in parse_seeds(cmd.seeds)]
    for flag, seed in seeds:
        if not 0 <= seed <= SEED_MAX:
            raise ValueError(f"{flag}: expected an integer in [0, 2**32 - 1], got {seed}")


PresetInt = Annotated[int | None, optional("INT", "the preset's")]
PresetFloat = Annotated[float | None, optional("FLOAT", "the preset's")]


@dataclasses.dataclass(frozen=True)
class LearnerFlags:
    """MADDPG settings over the preset, the same for every run (None: the preset's value).
    Only the flags given become overrides, so a run started before a flag existed resumes
    unchanged."""

    hidden: Annotated[tuple[int, ...] | None, optional("INT [INT ...]", "the preset's")] = None
    """MADDPG hidden widths (paper: 128 128)."""
    batch_size: PresetInt = None
    """MADDPG batch size (paper: 64)."""
    buffer_size: PresetInt = None
    """Replay capacity (paper: 10000)."""
    learning_starts: PresetInt = None
    """Transitions stored before the first update (paper: 1000)."""
    update_every: PresetInt = None
    """Env steps between update rounds (paper: 1)."""
    actor_lr: PresetFloat = None
    """Actor Adam learning rate (paper: 1e-3)."""
    critic_lr: PresetFloat = None
    """Critic Adam learning rate (paper: 1e-3)."""
    gamma: PresetFloat = None
    """Discount factor (paper: 0.95)."""
    noise_std_start: PresetFloat = None
    """Exploration std at step 0, as a fraction of the action half-range (library: 0.5)."""
    noise_std_end: PresetFloat = None
    """Exploration std after --noise-decay-steps, held from then on (library: 0.05)."""
    noise_decay_steps: PresetInt = None
    """Env steps over which the std anneals linearly from start to end (library: 50000)."""

    def overrides(self) -> dict[str, Any]:
        """The flags given, as MADDPGConfig overrides."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


def learner_args(maddpg: Mapping[str, Any]) -> list[str]:
    """The ``jaxcl curriculum`` flags that give the MADDPG overrides ``maddpg`` back
    (:class:`LearnerFlags` and ``--share-params``).

    Raises:
        ValueError: an override without a flag (the line would train another learner).
    """
    names = {f.name for f in dataclasses.fields(LearnerFlags)}
    argv = []
    for key, value in sorted(maddpg.items()):
        flag = "--" + key.replace("_", "-")
        if key == "share_params" and value is True:
            argv.append(flag)
        elif key in names and value is not None:
            argv += [flag, *map(str, value if isinstance(value, list | tuple) else [value])]
        else:
            raise ValueError(
                f"--executor print: the MADDPG override {key}={value!r} has no jaxcl curriculum "
                "flag, so no printed line could train this learner; run the sweep with "
                "--executor local or ray"
            )
    return argv
