"""How soon the guardian turns the heater off after its master dies or freezes, printed
(nothing asserted): real fmpy masters (guarded_master.py) on hw-rig-emulator, killed with
SIGKILL or stopped with SIGSTOP at a random point of a sample, --trials times each. The
delay runs from the signal (time.monotonic, CLOCK_MONOTONIC) to the guardian's write of the
D/A's high byte in the emulator's trace (the same clock). Goals (issue 26): under 50 ms for
a death, under watchdog_timeout + 50 ms for a freeze.

    .venv/bin/python tests/python/guardian_latency.py --trials 20
"""

import argparse
import pathlib
import random
import signal
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from emulator_process import Card  # noqa: E402
from test_guardian import TIMEOUT, fmpy_master  # noqa: E402


def trial(how):
    with tempfile.TemporaryDirectory() as folder:
        card = Card(pathlib.Path(folder))
        master = fmpy_master(card)
        try:
            master.wait_for("heating")
            time.sleep(random.uniform(0.0, 0.1))
            sent = time.monotonic()
            master.process.send_signal(how)
            if not card.wait_for_note(TIMEOUT + 2.0):
                raise RuntimeError("the guardian wrote no note")
            written, pid, code = card.da_writes()[-1]
            if code != 0 or pid == master.process.pid:
                raise RuntimeError(f"the last D/A write was code {code} by process {pid}")
            return written - sent
        finally:
            master.process.send_signal(signal.SIGCONT)
            master.kill()
            card.close()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    random.seed(args.seed)
    print("| master's end | trials | median (ms) | max (ms) | goal (ms) |\n|---|---|---|---|---|")
    for name, how, goal in [("SIGKILL (death)", signal.SIGKILL, 50.0), ("SIGSTOP (freeze)", signal.SIGSTOP, 1e3 * TIMEOUT + 50.0)]:
        delays = sorted(1e3 * trial(how) for _ in range(args.trials))
        print(f"| {name} | {len(delays)} | {delays[len(delays) // 2]:.1f} | {delays[-1]:.1f} | {goal:.0f} |")


if __name__ == "__main__":
    main()
