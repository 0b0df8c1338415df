"""python -m bench [name ...]: run the benchmarks and print their tables (markdown)."""
import importlib
import sys

ALL = ["model_bench", "sim_bench", "tracking_bench", "realtime_bench", "fault_bench", "stop_bench"]


def main(argv):
    names = argv or ALL
    for n in names:
        print(f"\n## bench/{n}.py", flush=True)
        importlib.import_module(f"bench.{n}").run()


if __name__ == "__main__":
    main(sys.argv[1:])
