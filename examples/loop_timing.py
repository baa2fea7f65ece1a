"""How long the 300 s closed loop of Fig. 10 (3000 steps, heating plant and multiple-model
controller) takes in each master, measured side by side in one run: the Rust master
(examples/closed_loop, `--time`), fmpy (examples/closed_loop.py), OMSimulator's Python API
(examples/omsimulator_loop.py), and the SSP in OMSimulator's command line and in the fmpy
runner (examples/run_ssp.py). Each figure is the median wall time of several runs, each run
including the instantiation of the FMUs (for the command line, the whole process).

    PYTHONPATH=../shared/tools/omsimulator/lib/x86_64-linux-gnu .venv/bin/python examples/loop_timing.py [--runs 5]
"""

import argparse
import pathlib
import re
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
import closed_loop  # noqa: E402
import omsimulator_loop  # noqa: E402
import run_ssp  # noqa: E402

CONTROLLER = "MultipleModelController"


def median_seconds(runs, job):
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        job()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dist", default=str(ROOT / "dist"))
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--tools", default=str(ROOT.parent / "shared" / "tools"))
    args = parser.parse_args()
    dist, scenario = pathlib.Path(args.dist), closed_loop.SCENARIOS["fig10"]
    rust = subprocess.run(["cargo", "run", "--release", "--quiet", "-p", "closed-loop", "--", "--dist", str(dist), "--time", str(args.runs * 20)],
                          cwd=ROOT, check=True, capture_output=True, text=True).stdout
    figures = {"Rust master (libloading)": float(re.search(r"multiple_model_tuned median ([0-9.]+) s", rust).group(1))}
    figures["fmpy (FMU2Slave loop)"] = median_seconds(args.runs, lambda: closed_loop.run(dist, CONTROLLER, None, scenario))
    with tempfile.TemporaryDirectory() as work:
        figures["OMSimulator, Python API"] = median_seconds(
            args.runs, lambda: omsimulator_loop.run(dist, "HeatingPlant", CONTROLLER, None, scenario, tempfile.mkdtemp(dir=work)))
        omsimulator = pathlib.Path(args.tools) / "omsimulator" / "bin" / "OMSimulator"
        figures["OMSimulator, command line, ClosedLoop.ssp"] = median_seconds(
            args.runs, lambda: subprocess.run([str(omsimulator), "--stopTime=300", f"--tempDir={work}", f"--resultFile={work}/r.csv",
                                               str(dist / "ClosedLoop.ssp")], check=True, capture_output=True))
    figures["fmpy runner, ClosedLoop.ssp"] = median_seconds(args.runs, lambda: run_ssp.simulate_ssp(dist / "ClosedLoop.ssp"))
    reference = figures["Rust master (libloading)"]
    print(f"{'master':<44} {'median s':>10} {'x Rust':>8}")
    for name, seconds in figures.items():
        print(f"{name:<44} {seconds:>10.4f} {seconds / reference:>8.0f}")


if __name__ == "__main__":
    main()
