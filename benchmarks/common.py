"""Small helpers shared by the benchmark scripts: the shared command-line arguments and the CLI builder.

Every script's ``Args`` dataclass derives from ``CommonArgs`` (``--out``, ``--noise-std``), or
from ``EnvArgs`` (those and ``--env ID``) for the scripts that run on any registered id, and
builds its environments with ``make_env`` / ``make_vec``, so an argument added here reaches
every script. A script redeclares a field to change its default (e.g. its own ``--out``), with
the constraints it keeps.

Each field declares, with ``arg``, the values it accepts (a lower bound, > 0, names to choose
from, a parse function, a check against the other options or the environment); ``parse_args``
refuses any other value before the script does any work, in argparse's format (the usage line,
``error: argument --name: ...``, exit status 2).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, TypeVar

import gymnasium as gym
import numpy as np

T = TypeVar("T")
DEFAULT_ENV = "TwoLinkISS-v0"


def env_field():
    """The shared ``--env ID`` argument: any environment id that iac_gym registers."""
    import iac_gym

    return arg(DEFAULT_ENV, f"registered environment id, one of {', '.join(iac_gym.ENV_IDS)}",
               choices=iac_gym.ENV_IDS)


def check_env_id(env_id: str) -> str:
    """``env_id`` if iac_gym registers it, else exit with the list of ids."""
    import iac_gym

    if env_id not in iac_gym.ENV_IDS:
        raise SystemExit(f"--env must be one of {', '.join(iac_gym.ENV_IDS)}, got {env_id!r}")
    return env_id


def arg(default: Any, help: str, *, low: float | None = None, positive: bool = False,
        choices: Iterable[str] | None = None, parse: Callable[[str], Any] | None = None,
        check: Callable[[Any, Any], None] | None = None, nargs: int | None = None, distinct: bool = False) -> Any:
    """A dataclass field that ``parse_args`` turns into ``--name`` with this default and help.

    The keywords declare which values the option takes; the parser refuses any other value
    before the script starts, with argparse's usage line and ``error: argument --name: ...``
    (exit status 2). For a list option they apply to each item.

    - ``low``: the smallest value (inclusive); ``positive``: the value must be > 0. A float is
      always finite (``nan`` and ``inf`` are refused).
    - ``choices``: the accepted names.
    - ``parse``: the function that makes the value from its text, in place of the field's type;
      it raises ``ValueError`` with the reason to refuse a text.
    - ``check``: ``check(value, args)`` runs once every option is parsed (and ``--quick``
      applied), for what depends on other options or on building the environment; it raises
      ``ValueError`` with the reason.
    - ``nargs``: a list option takes exactly this many values (else one or more).
    - ``distinct``: a list option takes each value once (each names a run: a seed, a learner).
    """
    metadata = {"help": help, "low": low, "positive": positive,
                "choices": None if choices is None else tuple(choices), "parse": parse,
                "check": check, "nargs": nargs, "distinct": distinct}
    if isinstance(default, (list, range)):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def seeds_arg(default: list[int]) -> Any:
    """The ``--seeds`` option of the scripts that repeat a run over seeds."""
    return arg(list(default), "seeds, one run per seed", low=0, distinct=True)


def seed_arg(help: str) -> Any:
    """The ``--seed`` option (one seed, >= 0) of the scripts that run once."""
    return arg(0, help, low=0)


class _Value:
    """The argparse ``type=`` of an option (of each item of a list option): the text converted by
    the field's type or ``parse``, then checked against the field's declared bounds and choices."""

    def __init__(self, base: type, metadata: Mapping):
        self.base = base
        self.parse = metadata.get("parse")
        self.low = metadata.get("low")
        self.positive = metadata.get("positive", False)
        self.choices = metadata.get("choices")
        self.__name__ = getattr(self.parse, "__name__", base.__name__)  # argparse: "invalid int value: 'x'"

    def __call__(self, text: str) -> Any:
        if self.parse is not None:
            try:
                value = self.parse(text)
            except ValueError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None
        else:
            value = self.base(text)  # a ValueError: argparse's "invalid int value: 'x'"
        if isinstance(value, float) and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if self.low is not None and value < self.low:
            raise argparse.ArgumentTypeError(f"must be >= {self.low}, got {text}")
        if self.positive and not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        if self.choices is not None and value not in self.choices:
            raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(self.choices)})")
        return value


def vector_text(d: int, low: float = -np.inf, high: float = np.inf) -> Callable[[str], str]:
    """A ``parse`` for ``arg``: text ``'a,b,...'`` of ``d`` finite numbers in [low, high], kept as text."""

    def vector(text: str) -> str:
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise ValueError(f"expected {d} comma-separated numbers like {','.join(['0.5'] * d)}, "
                             f"got {text!r}") from None
        if len(values) != d:
            raise ValueError(f"expected {d} comma-separated numbers, got {len(values)} in {text!r}")
        if not all(low <= v <= high for v in values):
            raise ValueError(f"expected {d} finite numbers in [{low:g}, {high:g}], got {text!r}")
        return text

    return vector


def json_object(text: str) -> str:
    """A ``parse`` for ``arg``: the text of a JSON object (kept as text)."""
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise ValueError(f"must be a JSON object ({{...}}), got {text!r}")
    return text


def checkout(text: str) -> str:
    """A ``parse`` for ``arg``: a folder holding an ``iac_gym`` package (a checkout of iac-gym)."""
    if not text or not (Path(text).resolve() / "iac_gym").is_dir():
        raise ValueError(f"must be a checkout holding an iac_gym package, got {text!r}")
    return text


def env_accepts(kwargs_of: Callable[[Any, Any], dict], env_id: str | None = None) -> Callable[[Any, Any], None]:
    """A ``check`` for ``arg``: the value is refused unless ``gym.make(env_id, **kwargs_of(value, args))``
    builds (no trial runs), so the environment's own validation names what is wrong. ``env_id``:
    the script's ``--env`` (the paper's id where it has none) unless given."""

    def check(value: Any, args: Any) -> None:
        import iac_gym  # noqa: F401  (registers the environments)

        target = env_id or getattr(args, "env", DEFAULT_ENV)
        try:
            gym.make(target, **kwargs_of(value, args)).close()
        except TypeError as exc:
            unknown = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
            raise ValueError(f"{target} takes no argument {unknown.group(1)!r}" if unknown else str(exc)) from None
        except Exception as exc:  # the environment's refusal, whatever its type
            raise ValueError(f"{target} refuses it: {exc}") from None

    return check


@dataclasses.dataclass
class CommonArgs:
    """The arguments every benchmark script takes."""

    out: str = arg("results", "output folder (results/ is git-ignored)")
    noise_std: float = arg(0.0, "the environment's measurement noise on the cost (rad, rad/s); 0: the exact J", low=0)


@dataclasses.dataclass
class EnvArgs(CommonArgs):
    """The shared arguments plus ``--env``, for the scripts that run on any registered id."""

    env: str = env_field()


def env_id_of(args: CommonArgs) -> str:
    """The benchmark's environment id: ``--env`` where the script has it, else the paper's."""
    return check_env_id(getattr(args, "env", DEFAULT_ENV))


def env_settings(args: CommonArgs) -> dict:
    """Keyword arguments of the benchmark's environment that the shared arguments set."""
    return {"noise_std": args.noise_std} if args.noise_std else {}


def make_env(args: CommonArgs, **kwargs) -> gym.Env:
    """The benchmark's environment: ``gym.make`` with the shared arguments, then ``kwargs``."""
    import iac_gym  # noqa: F401  (registers the environments)

    return gym.make(env_id_of(args), **{**env_settings(args), **kwargs})


def make_vec(args: CommonArgs, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
    """The benchmark's vector environment of ``num_envs`` copies (``gym.make_vec``)."""
    import iac_gym  # noqa: F401

    return gym.make_vec(env_id_of(args), num_envs=num_envs, **{**env_settings(args), **kwargs})


def _parser(cls: type, description: str, suppress: bool = False) -> argparse.ArgumentParser:
    """The CLI of ``cls``; with ``suppress`` only the options given on the command line are set."""
    parser = argparse.ArgumentParser(description=description,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kwargs = dict(default=argparse.SUPPRESS if suppress else default, help=f.metadata.get("help", ""))
        if isinstance(default, bool):
            kwargs["action"] = argparse.BooleanOptionalAction
        elif isinstance(default, (list, tuple)):
            kwargs.update(nargs=f.metadata.get("nargs") or "+",
                          type=_Value(type(default[0]) if default else str, f.metadata))
        else:
            kwargs["type"] = _Value(type(default), f.metadata)
        parser.add_argument(option(f.name), **kwargs)
    return parser


def option(name: str) -> str:
    """The command-line option of the field ``name``: ``--name-with-dashes``."""
    return "--" + name.replace("_", "-")


def parse_args(cls: type[T], description: str, argv: list[str] | None = None) -> T:
    """Build an argparse CLI from a dataclass whose fields are declared with ``arg``.

    A class with a ``quick`` field and a ``QUICK`` dict of presets gets them with ``--quick``,
    for the options not given on the command line: explicit options win. Then each field's
    ``check`` runs (and a ``distinct`` list is checked for repeats); a value it refuses exits as
    argparse does (usage, ``error: argument --name: ...``, status 2). Parsing runs no trial and writes nothing.
    """
    parser = _parser(cls, description)
    args = cls(**vars(parser.parse_args(argv)))
    if getattr(args, "quick", False):
        explicit = vars(_parser(cls, description, suppress=True).parse_args(argv))
        for name, value in getattr(cls, "QUICK", {}).items():
            if name not in explicit:
                setattr(args, name, value)
    for f in dataclasses.fields(cls):
        value = getattr(args, f.name)
        repeated = [v for i, v in enumerate(value) if v in value[:i]] if f.metadata.get("distinct") else []
        if repeated:
            parser.error(f"argument {option(f.name)}: each value once, got {repeated[0]} more than once")
        check = f.metadata.get("check")
        if check is None:
            continue
        try:
            for item in (value if isinstance(value, list) else [value]):
                check(item, args)
        except ValueError as exc:
            parser.error(f"argument {option(f.name)}: {exc}")
    return args


def first_trial(mask: np.ndarray) -> float:
    """1-based trial at which ``mask`` (trials,) first holds; inf if never."""
    hits = np.flatnonzero(mask)
    return float(hits[0] + 1) if hits.size else np.inf


class _Tee:
    """A text stream writing to several streams."""

    def __init__(self, *streams):
        self.streams = streams

    def write(self, text: str) -> int:
        for s in self.streams:
            s.write(text)
        return len(text)

    def flush(self) -> None:
        for s in self.streams:
            s.flush()


@contextlib.contextmanager
def tee_stdout(path: Path | None, *streams) -> Iterator[None]:
    """Print as usual and also write everything printed (stdout, not tqdm's stderr) to ``path``
    (unless None) and to ``streams``."""
    with contextlib.ExitStack() as stack:
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            streams += (stack.enter_context(open(path, "w")),)
        stack.enter_context(contextlib.redirect_stdout(_Tee(sys.stdout, *streams)))
        yield


def markdown_row(cells: list[Any]) -> str:
    """One line of a Markdown pipe table (cells formatted with ``str``)."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def markdown_table(header: list[str], rows: list[list[Any]] = ()) -> str:
    """A Markdown pipe table: ``header``, its rule, then one line per row (none: print the rows
    with ``markdown_row`` as they are measured)."""
    return "\n".join([markdown_row(header), markdown_row(["---"] * len(header)), *map(markdown_row, rows)])


class TimedEnv(gym.Wrapper):
    """Accumulates the wall time spent in ``step``, s."""

    def __init__(self, env):
        super().__init__(env)
        self.step_time = 0.0

    def step(self, action):
        t0 = time.perf_counter()
        out = self.env.step(action)
        self.step_time += time.perf_counter() - t0
        return out


def median_seconds(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median time of ``fn()`` over ``repeats`` calls by ``clock`` (default the wall clock), s."""
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def machine_line() -> str:
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def page_field() -> Any:
    """The ``--page DIR`` argument of the scripts that write a results page."""
    return arg("", "also copy this run's results page (index.md) and its figures into this folder, "
                   "e.g. docs/measured/NAME (the documentation's results pages)")


def new_run_id(script: str) -> str:
    """A run's id: the script, the UTC start time and 6 random hex digits (stamped in its page and figures)."""
    import secrets

    return f"{Path(script).stem}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{secrets.token_hex(3)}"


RUN_ID_KEY = "iac-gym run id"
"""The PNG text key under which a results figure carries its run's id."""


class ResultsPage:
    """The Markdown page of one benchmark run: its verdict, its tables, its figures, how to reproduce it.

    A script creates one page at its start (``ResultsPage(title, __file__)``), adds its text and
    tables with ``add`` and its figures with ``figure`` (each saved with the run's id in its PNG
    metadata, ``RUN_ID_KEY``, and in a corner of the image), states what the run shows with
    ``verdict`` (a few sentences, or a claims table: see ``claims_verdict``), and ends with
    ``write(out, page_dir)``: ``out/index.md``, and with ``page_dir`` (``--page``) a copy of the page
    and its figures there. The page opens with the verdict, then the run (the command, the date,
    the machine, its load, the wall time and the run id, which every figure carries too, so a
    table and a figure can be checked to come from one run), then what was measured.
    """

    def __init__(self, title: str, script: str, argv: list[str] | None = None):
        self.title = title
        self.script = Path(script).name
        self.argv = list(sys.argv[1:] if argv is None else argv)
        self.run_id = new_run_id(script)
        self.started = time.time()
        self._t0 = time.perf_counter()
        self.parts: list[str] = []
        self.figures: list[Path] = []
        self.summary = ""

    @property
    def command(self) -> str:
        import shlex

        return " ".join(["python", f"benchmarks/{self.script}", *map(shlex.quote, self.argv)])

    def add(self, markdown: str, at: int | None = None) -> None:
        """Append Markdown (a paragraph, a table, a heading) to the page, or insert it before part ``at``."""
        self.parts.insert(len(self.parts) if at is None else at, markdown.strip("\n"))

    def verdict(self, markdown: str) -> None:
        """What the run shows, in a few sentences or a claims table: the page opens with it."""
        if not markdown.strip():
            raise ValueError("verdict must say what the run shows, got an empty text")
        self.summary = markdown.strip("\n")

    def figure(self, fig, path: Path, caption: str) -> Path:
        """Save a matplotlib figure to ``path`` stamped with the run id, and show it on the page."""
        fig.text(0.995, 0.005, f"run {self.run_id}", ha="right", va="bottom", fontsize=6, color="0.45")
        fig.tight_layout(rect=(0, 0.02, 1, 1))
        fig.savefig(path, metadata={RUN_ID_KEY: self.run_id})
        self.figures.append(Path(path))
        self.add(f"![{caption}]({Path(path).name})")
        return Path(path)

    @contextlib.contextmanager
    def report(self, path: Path | None = None) -> Iterator[None]:
        """Print as usual; what the block prints (stdout, not tqdm's stderr: Markdown) becomes the page's
        text, before the figures saved meanwhile, and with ``path`` is also written there."""
        import io

        buffer, at = io.StringIO(), len(self.parts)
        with tee_stdout(path, buffer):
            yield
        self.add(buffer.getvalue(), at=at)

    def header(self) -> str:
        """The run: its id, date and wall time, its command, the machine and its load."""
        load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
        date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(self.started))
        return run_lines(self.run_id, date, f"{time.perf_counter() - self._t0:.0f} s", self.command, machine_line(),
                         load)

    def text(self) -> str:
        if not self.summary:
            raise ValueError(f"the page of {self.script} has no verdict: call page.verdict(...) before write")
        measured = [] if self.parts and self.parts[0].startswith("## ") else ["## Measured"]
        return "\n\n".join([f"# {self.title}", "## Verdict", self.summary, "## The run", self.header(), *measured,
                            *self.parts]) + "\n"

    def write(self, out: Path, page_dir: str | Path = "") -> Path:
        """Write ``out/index.md``; with ``page_dir``, copy it and its figures there too."""
        import shutil

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        text = self.text()
        path = out / "index.md"
        path.write_text(text)
        if page_dir:
            target = Path(page_dir)
            target.mkdir(parents=True, exist_ok=True)
            for old in target.glob("*.png"):
                old.unlink()  # figures of an earlier run must not linger beside this run's page
            for fig in self.figures:
                shutil.copy2(fig, target / fig.name)
            (target / "index.md").write_text(text)
        return path


def run_lines(run_id: str, date: str, wall: str, command: str, machine: str, load: str) -> str:
    """The "The run" section of a results page (``page_run_id`` reads the id back)."""
    return (f"- run `{run_id}`, started {date}, wall time {wall}\n- command: `{command}`\n"
            f"- machine: {machine}; load (1, 5, 15 min) at the end: {load}")


RUN_LINE = re.compile(r"^- run `([\w.-]+-\d{8}T\d{6}Z-[0-9a-f]{6})`", re.M)


def page_run_id(text: str) -> str | None:
    """The run id a results page states (``ResultsPage.header``), or None."""
    m = RUN_LINE.search(text)
    return m.group(1) if m else None


def claims_table(claims: list[dict], header: str = "claim") -> str:
    """The Markdown table of a run's claims (dicts with ``claim``, ``holds``, ``evidence``)."""
    cell = lambda text: str(text).replace("|", "\\|")  # noqa: E731
    return markdown_table([header, "holds", "evidence"],
                          [[cell(c["claim"]), "yes" if c["holds"] else "NO", cell(c["evidence"])] for c in claims])


def claims_verdict(claims: list[dict], noun: str = "claims", header: str = "claim") -> str:
    """A verdict from claims: how many hold (naming those that do not), then their table."""
    failed = [c["claim"] for c in claims if not c["holds"]]
    head = (f"All {len(claims)} {noun} hold." if not failed else
            f"{len(claims) - len(failed)} of {len(claims)} {noun} hold; not: {'; '.join(failed)}.")
    return head + "\n\n" + claims_table(claims, header)


def read_run_id(png: Path) -> str | None:
    """The run id a results figure was saved with (``ResultsPage.figure``), or None."""
    from PIL import Image

    with Image.open(png) as image:
        return image.text.get(RUN_ID_KEY)
