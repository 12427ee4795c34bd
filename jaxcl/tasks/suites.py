"""Suites: TOML files listing tasks, with the built-in ones shipped as package data.

A suite file (read with the standard library's ``tomllib``)::

    name = "my-suite"                 # optional, defaults to the file stem
    description = "why these tasks"   # optional
    family = "spread"                 # optional default family for every task

    [defaults]                        # optional default parameters for every task
    max_cycles = 25

    [[tasks]]
    name = "spread-n2-m2"             # required, unique within the suite
    n_agents = 2                      # any parameter of the family's record
    n_landmarks = 2

    [[tasks]]
    name = "walkers-3"
    family = "multiwalker"            # overrides the suite's family
    n_walkers = 3

Keys are exactly the fields of :class:`~jaxcl.tasks.SpreadTask` /
:class:`~jaxcl.tasks.MultiWalkerTask`. Every error (unreadable TOML, unknown family, unknown or
mistyped key, duplicate name, wrongly typed or out-of-range value) raises ``ValueError`` naming the
file, the task and the key; an unknown key comes with the closest valid one.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib.resources
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from jaxcl.tasks.records import FAMILIES, Task, family_keys

_SUITE_KEYS = ("name", "description", "family", "defaults", "tasks")


@dataclasses.dataclass(frozen=True)
class Suite:
    """An ordered, named collection of tasks with unique names.

    Attributes:
        name: the suite's name (the file's ``name`` key, else the file stem).
        path: the file it was read from.
        tasks: the tasks, in file order.
        description: the file's ``description`` (why these tasks), possibly empty.
    """

    name: str
    path: Path
    tasks: tuple[Task, ...]
    description: str = ""

    def __len__(self) -> int:
        return len(self.tasks)

    def __iter__(self) -> Iterator[Task]:
        return iter(self.tasks)

    @property
    def names(self) -> tuple[str, ...]:
        """Task names, in order."""
        return tuple(t.name for t in self.tasks)

    @property
    def families(self) -> tuple[str, ...]:
        """Families present in the suite, in order of first appearance."""
        return tuple(dict.fromkeys(t.family for t in self.tasks))

    def get(self, name: str) -> Task:
        """The task called ``name``.

        Raises:
            ValueError: no such task; the message lists the suite's task names.
        """
        for task in self.tasks:
            if task.name == name:
                return task
        raise ValueError(
            f"unknown task {name!r} in suite {self.name!r}{_suggest(name, self.names)}; "
            f"available: {', '.join(self.names)}"
        )


def _suggest(word: str, choices: tuple[str, ...] | list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _builtin_dir() -> importlib.resources.abc.Traversable:
    return importlib.resources.files("jaxcl.tasks") / "suites"


def available_suites() -> tuple[str, ...]:
    """Names of the built-in suites (``jaxcl/tasks/suites/*.toml``), sorted."""
    files = [p.name for p in _builtin_dir().iterdir()]
    return tuple(sorted(f.removesuffix(".toml") for f in files if f.endswith(".toml")))


def _resolve(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists() or isinstance(name_or_path, Path):
        if not path.is_file():
            raise ValueError(f"{path}: no such suite file")
        return path
    name = str(name_or_path)
    if name in available_suites():
        return Path(str(_builtin_dir() / f"{name}.toml"))
    raise ValueError(
        f"unknown suite {name!r}{_suggest(name, available_suites())}; built-in suites: "
        f"{', '.join(available_suites())} (or give a path to a .toml file)"
    )


def _parse_task(path: Path, index: int, raw: Any, suite_family: Any, defaults: dict) -> Task:
    label = f"{path}: task #{index}"
    if not isinstance(raw, dict):
        raise ValueError(f"{label}: expected a table ([[tasks]]), got {type(raw).__name__}")
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"{label}: key 'name': expected a non-empty string, got {name!r}")
    label = f"{path}: task {name!r}"
    family = raw.get("family", suite_family)
    if family is None:
        raise ValueError(
            f"{label}: key 'family': missing (no suite-level family either); "
            f"expected one of: {', '.join(FAMILIES)}"
        )
    if family not in FAMILIES:
        raise ValueError(
            f"{label}: key 'family': unknown family {family!r}"
            f"{_suggest(str(family), list(FAMILIES))}; expected one of: {', '.join(FAMILIES)}"
        )
    valid = family_keys(family)
    params: dict[str, Any] = {}
    for source, table in (("[defaults]", defaults), (None, raw)):
        for key, value in table.items():
            if key == "family":
                continue
            if key not in valid:
                where = f" (from {source})" if source else ""
                raise ValueError(
                    f"{label}: key {key!r}{where}: unknown key for family {family!r}"
                    f"{_suggest(key, valid)}; valid keys: {', '.join(valid)}"
                )
            params[key] = value
    try:
        return FAMILIES[family](**params)
    except ValueError as err:
        # Records raise "<key>: <problem>".
        key, _, problem = str(err).partition(": ")
        raise ValueError(f"{label}: key {key!r}: {problem}") from err


def load_suite(name_or_path: str | Path) -> Suite:
    """Reads a suite: a built-in one by name, or any TOML file by path.

    Args:
        name_or_path: a built-in suite name (see :func:`available_suites`), or a path. A ``str``
            ending in ``.toml`` or naming an existing file, and any ``Path``, is read as a file.

    Returns:
        The :class:`Suite`, tasks in file order.

    Raises:
        ValueError: unknown suite name (lists the built-in ones), missing or unreadable file,
            or any error in the file (names the file, the task and the key).
    """
    path = _resolve(name_or_path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML ({err})") from err
    except OSError as err:
        raise ValueError(f"{path}: cannot read ({err.strerror or err})") from err
    for key in data:
        if key not in _SUITE_KEYS:
            raise ValueError(
                f"{path}: key {key!r}: unknown top-level key{_suggest(key, _SUITE_KEYS)}; "
                f"valid keys: {', '.join(_SUITE_KEYS)}"
            )
    name = data.get("name", path.stem)
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise ValueError(f"{path}: key {key!r}: expected a string, got {value!r}")
    suite_family = data.get("family")
    if suite_family is not None and suite_family not in FAMILIES:
        raise ValueError(
            f"{path}: key 'family': unknown family {suite_family!r}"
            f"{_suggest(str(suite_family), list(FAMILIES))}; expected one of: {', '.join(FAMILIES)}"
        )
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ValueError(f"{path}: key 'defaults': expected a table, got {defaults!r}")
    raw_tasks = data.get("tasks")
    if not isinstance(raw_tasks, list) or not raw_tasks:
        raise ValueError(f"{path}: key 'tasks': expected at least one [[tasks]] table")
    tasks: list[Task] = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_tasks):
        task = _parse_task(path, i, raw, suite_family, defaults)
        if task.name in seen:
            raise ValueError(f"{path}: task {task.name!r}: key 'name': duplicate task name")
        seen.add(task.name)
        tasks.append(task)
    return Suite(name=name, path=path, tasks=tuple(tasks), description=description.strip())


def get_task(name: str, suite: str | Path | Suite | None = None) -> Task:
    """Looks a task up by name.

    Args:
        name: the task's name.
        suite: where to look: a :class:`Suite`, a suite name or path; ``None`` searches every
            built-in suite (a task shared by several built-in suites is the same record in each).

    Returns:
        The task record.

    Raises:
        ValueError: unknown task (the message lists the available task names) or unknown suite.
    """
    if suite is not None:
        return (suite if isinstance(suite, Suite) else load_suite(suite)).get(name)
    names: dict[str, Task] = {}
    for suite_name in available_suites():
        for task in load_suite(suite_name):
            names.setdefault(task.name, task)
    if name in names:
        return names[name]
    listed = sorted(names)
    raise ValueError(
        f"unknown task {name!r}{_suggest(name, listed)}; built-in tasks: {', '.join(listed)}"
    )
