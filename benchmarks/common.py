"""Small helpers shared by the benchmark scripts: the shared command-line arguments and the CLI builder.

Every script's ``Args`` dataclass derives from ``CommonArgs`` (``--out``, ``--noise-std``), or
from ``EnvArgs`` (those and ``--env ID``) for the scripts that run on any registered id, and
builds its environments with ``make_env`` / ``make_vec``, so an argument added here reaches
every script. A script redeclares a field to change its default (e.g. its own ``--out``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Iterator, TypeVar

import gymnasium as gym
import numpy as np

T = TypeVar("T")
DEFAULT_ENV = "TwoLinkISS-v0"


def env_field():
    """The shared ``--env ID`` argument: any environment id that iac_gym registers."""
    import iac_gym

    return dataclasses.field(default=DEFAULT_ENV, metadata={
        "help": f"registered environment id, one of {', '.join(iac_gym.ENV_IDS)}"})


def check_env_id(env_id: str) -> str:
    """``env_id`` if iac_gym registers it, else exit with the list of ids."""
    import iac_gym

    if env_id not in iac_gym.ENV_IDS:
        raise SystemExit(f"--env must be one of {', '.join(iac_gym.ENV_IDS)}, got {env_id!r}")
    return env_id


def arg(default: Any, help: str) -> Any:
    """A dataclass field that ``parse_args`` turns into ``--name`` with this default and help."""
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata={"help": help})
    return dataclasses.field(default=default, metadata={"help": help})


def seeds_arg(default: list[int]) -> Any:
    """The ``--seeds`` option of the scripts that repeat a run over seeds."""
    return arg(list(default), "seeds, one run per seed")


@dataclasses.dataclass
class CommonArgs:
    """The arguments every benchmark script takes."""

    out: str = arg("results", "output folder (results/ is git-ignored)")
    noise_std: float = arg(0.0, "the environment's measurement noise on the cost (rad, rad/s); 0: the exact J")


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
            kwargs.update(nargs="+", type=type(default[0]) if default else str)
        else:
            kwargs["type"] = type(default)
        parser.add_argument("--" + f.name.replace("_", "-"), **kwargs)
    return parser


def parse_args(cls: type[T], description: str, argv: list[str] | None = None) -> T:
    """Build an argparse CLI from a dataclass whose fields carry ``metadata={"help": ...}``.

    A class with a ``quick`` field and a ``QUICK`` dict of presets gets them with ``--quick``,
    for the options not given on the command line: explicit options win.
    """
    args = cls(**vars(_parser(cls, description).parse_args(argv)))
    if getattr(args, "quick", False):
        explicit = vars(_parser(cls, description, suppress=True).parse_args(argv))
        for name, value in getattr(cls, "QUICK", {}).items():
            if name not in explicit:
                setattr(args, name, value)
    return args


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


def median_seconds(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls, s."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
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
    """The Markdown page of one benchmark run: its tables, its figures, how to reproduce it.

    A script creates one page at its start (``ResultsPage(title, __file__)``), adds its text and
    tables with ``add`` and its figures with ``figure`` (each saved with the run's id in its PNG
    metadata, ``RUN_ID_KEY``, and in a corner of the image), and ends with ``write(out, page_dir)``:
    ``out/index.md``, and with ``page_dir`` (``--page``) a copy of the page and its figures there.
    The page's header gives the command, the date, the machine, its load and the wall time, and
    the same run id, so a table and a figure can be checked to come from one run.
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

    @property
    def command(self) -> str:
        import shlex

        return " ".join(["python", f"benchmarks/{self.script}", *map(shlex.quote, self.argv)])

    def add(self, markdown: str, at: int | None = None) -> None:
        """Append Markdown (a paragraph, a table, a heading) to the page, or insert it before part ``at``."""
        self.parts.insert(len(self.parts) if at is None else at, markdown.strip("\n"))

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
        load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
        date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(self.started))
        return (f"| run | command | date | machine | load (1, 5, 15 min) at the end | wall time |\n"
                f"| --- | --- | --- | --- | --- | --- |\n"
                f"| `{self.run_id}` | `{self.command}` | {date} | {machine_line()} | {load} | "
                f"{time.perf_counter() - self._t0:.0f} s |")

    def text(self) -> str:
        return "\n\n".join([f"# {self.title}", self.header(), *self.parts]) + "\n"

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


def read_run_id(png: Path) -> str | None:
    """The run id a results figure was saved with (``ResultsPage.figure``), or None."""
    from PIL import Image

    with Image.open(png) as image:
        return image.text.get(RUN_ID_KEY)
