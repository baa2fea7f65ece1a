"""hw-rig-emulator started by a test: the PCL-818HG and the rig in a process of their own,
served on a Unix socket in the test's folder, with the trace of every access (CLOCK_MONOTONIC
time, the accessing process's pid, direction, offset, byte; and the guardian's notes)."""

import csv
import pathlib
import subprocess
import time

from conftest import ROOT

EMULATOR = ROOT / "target" / "fmu" / "hw-rig-emulator"
DA_LOW, DA_HIGH = 0x04, 0x05


def complete_rows(trace):
    """The rows of a trace that may be being written: a last line without its newline is
    not read yet."""
    text = pathlib.Path(trace).read_text()
    return list(csv.DictReader(text[: text.rfind("\n") + 1].splitlines()))


class Card:
    def __init__(self, tmp_path, *options):
        self.socket = tmp_path / "card.sock"
        self.trace = tmp_path / "trace.csv"
        self.device = f"unix:{self.socket}"
        # With --knob-stdin, the test turns the fan knob through the emulator's standard input.
        stdin = subprocess.PIPE if "--knob-stdin" in options else None
        self.process = subprocess.Popen([str(EMULATOR), "--listen", self.device, "--trace", str(self.trace), *options], stdin=stdin, stdout=subprocess.PIPE, text=True)
        assert self.process.stdout.readline().startswith("hw-rig-emulator: serving"), "the emulator did not start"

    def turn_knob(self, volts):
        """Turns the fan knob (--knob-stdin) and waits until the emulator says it has."""
        self.process.stdin.write(f"{volts}\n")
        self.process.stdin.flush()
        said = self.process.stdout.readline()
        assert said.startswith("hw-rig-emulator: fan knob at ") and float(said.split(" at ")[1].split(" V")[0]) == float(volts), said

    def rows(self):
        return [dict(row, time=float(row["time"]), pid=int(row["pid"])) for row in complete_rows(self.trace)]

    def da_writes(self):
        """(time, pid, code) of every D/A write: the high byte latches high << 4 | low >> 4."""
        low, writes = 0, []
        for row in self.rows():
            if row["direction"] == "W" and int(row["offset"]) == DA_LOW:
                low = int(row["value"])
            elif row["direction"] == "W" and int(row["offset"]) == DA_HIGH:
                writes.append((row["time"], row["pid"], int(row["value"]) << 4 | low >> 4))
        return writes

    def notes(self):
        return [(row["time"], row["pid"], row["value"]) for row in self.rows() if row["direction"] == "N"]

    def wait_for_note(self, within):
        until = time.monotonic() + within
        while time.monotonic() < until:
            if self.notes():
                return self.notes()
            time.sleep(0.005)
        return []

    def close(self):
        self.process.kill()
        self.process.wait()
