"""Small helpers shared by the benchmark scripts."""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from typing import TypeVar

import numpy as np

T = TypeVar("T")


def parse_args(cls: type[T], description: str) -> T:
    """Build an argparse CLI from a dataclass whose fields carry ``metadata={"help": ...}``."""
    parser = argparse.ArgumentParser(description=description,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kwargs = dict(default=default, help=f.metadata.get("help", ""))
        if isinstance(default, bool):
            kwargs["action"] = argparse.BooleanOptionalAction
        elif isinstance(default, (list, tuple)):
            kwargs.update(nargs="+", type=type(default[0]) if default else str)
        else:
            kwargs["type"] = type(default)
        parser.add_argument("--" + f.name.replace("_", "-"), **kwargs)
    return cls(**vars(parser.parse_args()))


def median_seconds(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls, s."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def machine_line() -> str:
    import os

    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
