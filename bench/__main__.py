"""python -m bench [name ...]: run the benchmarks and print their tables (markdown).

Without names (``make bench``) every benchmark runs and what they print is also written to
docs/benchmarks.md, the measurements the README and docs/results.md point to."""
import datetime
import importlib
import os
import sys
from pathlib import Path

ALL = ["model_bench", "sim_bench", "tracking_bench", "realtime_bench", "fault_bench", "stop_bench", "responsiveness_bench", "stage_bench"]
OUT = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


class _Tee:
    def __init__(self, *streams):
        self.streams = streams

    def write(self, s):
        for st in self.streams:
            st.write(s)

    def flush(self):
        for st in self.streams:
            st.flush()


def main(argv):
    names = argv or ALL
    out = None
    if not argv:
        out = open(OUT.with_suffix(".md.part"), "w")
        out.write(f"# Benchmarks\n\nWritten by `make bench` on {datetime.date.today().isoformat()} "
                  f"({os.cpu_count()} CPUs); each table is measured side by side in one run.\n")
        sys.stdout = _Tee(sys.__stdout__, out)
    try:
        for n in names:
            print(f"\n## bench/{n}.py", flush=True)
            importlib.import_module(f"bench.{n}").run()
    finally:
        if out is not None:
            sys.stdout = sys.__stdout__
            out.close()
    if out is not None:                      # only a complete run replaces the file
        OUT.with_suffix(".md.part").replace(OUT)
        print(f"\nwritten to {OUT}")


if __name__ == "__main__":
    main(sys.argv[1:])
