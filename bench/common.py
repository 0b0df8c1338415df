"""Timing helpers shared by the benchmarks."""
import os
import time

import numpy as np


def per_call_us(fn, n_calls=20000, batches=25):
    """Median and p99 per-call time (us) over `batches` batches of n_calls // batches calls each."""
    per = max(1, n_calls // batches)
    out = []
    for _ in range(batches):
        t0 = time.perf_counter_ns()
        for _ in range(per):
            fn()
        out.append((time.perf_counter_ns() - t0) / per / 1e3)
    a = np.array(out)
    return float(np.median(a)), float(np.percentile(a, 99))


def table(title, header, rows):
    print(f"\n### {title}\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")


def machine():
    return f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}"
