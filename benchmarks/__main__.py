"""Run every ``benchmarks/bench_*.py`` module's ``main()`` and write its report.

Usage: ``python -m benchmarks`` (all) or ``python -m benchmarks filters planning``.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
import traceback
from pathlib import Path

from benchmarks import machine_info, write_report


def discover() -> list[str]:
    """Names ``<name>`` of the modules ``benchmarks/bench_<name>.py``, sorted."""
    here = [str(Path(__file__).resolve().parent)]
    return sorted(
        m.name.removeprefix("bench_")
        for m in pkgutil.iter_modules(here)
        if m.name.startswith("bench_")
    )


def main(argv: list[str] | None = None) -> int:
    names = discover()
    wanted = list(sys.argv[1:] if argv is None else argv) or names
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        print(f"unknown benchmark(s) {', '.join(unknown)}; choose from {', '.join(names)}")
        return 2
    failed = []
    for name in wanted:
        print(f"== {name} ...", flush=True)
        load, start = machine_info()["load"], time.perf_counter()
        try:
            body = importlib.import_module(f"benchmarks.bench_{name}").main()
            if not isinstance(body, str):
                raise TypeError(f"benchmarks.bench_{name}.main() must return markdown (str)")
        except Exception:
            # Benchmarks are independent: one that fails must not stop the others
            # from being measured and written. The exit status reports it.
            traceback.print_exc()
            failed.append(name)
            continue
        path = write_report(name, body, load_at_start=load)
        print(body)
        print(f"== {name}: {time.perf_counter() - start:.1f} s -> {path}", flush=True)
    if failed:
        print(f"benchmark(s) failed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
