"""The heater off when the master dies or freezes (issue 26). The card runs in a process of its
own, hw-rig-emulator, whose trace records every port access with the accessing process's
pid and CLOCK_MONOTONIC time (the clock of Python's time.monotonic on Linux). Each master
is a process the test starts (tests/python/guarded_master.py with fmpy, or the Rust
real-time example) on the socket backend, so HwBridge starts its guardian beside it. The
D/A is 0 to 5 V: 1.5 V is code round(1.5 / 5 * 4095) = 1229; code 0 is 0 V."""

import pathlib
import signal
import subprocess
import sys
import time
import zipfile

import pytest

from conftest import DIST, ROOT
from emulator_process import Card

# The guardian's answer is timed on the wall clock.
pytestmark = pytest.mark.wall_clock
MASTER = pathlib.Path(__file__).with_name("guarded_master.py")
# A death is answered within 50 ms, a freeze within watchdog_timeout + 50 ms (issue 26).
DEATH_BOUND = 0.05
TIMEOUT = 1.0


@pytest.fixture
def card(tmp_path):
    card = Card(tmp_path)
    yield card
    card.close()


class Master:
    """A master process; its lines are read as they come."""

    def __init__(self, command):
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=pathlib.Path(__file__).parent)
        self.lines = []

    def wait_for(self, prefix, within=30.0):
        until = time.monotonic() + within
        while time.monotonic() < until:
            line = self.process.stdout.readline()
            if not line:
                break
            self.lines.append(line.rstrip("\n"))
            if line.startswith(prefix):
                return line
        raise AssertionError(f"no line {prefix!r} from the master; it said:\n" + "\n".join(self.lines[-30:]))

    def rest(self):
        out, _ = self.process.communicate(timeout=30)
        self.lines += out.splitlines()
        return self.lines

    def kill(self):
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()


def fmpy_master(card, *options, fmu=DIST / "HwBridge.fmu"):
    return Master([sys.executable, str(MASTER), str(fmu), card.device, *options])


def assert_guardian_wrote_zero_last(card, master_pid, since):
    writes = card.da_writes()
    (_, note_pid, note), = card.notes()
    assert "guardian: heater off (0 V written to the D/A by the guardian" in note, note
    time_written, pid, code = writes[-1]
    assert (pid, code) == (note_pid, 0) and pid != master_pid, writes[-5:]
    # The master had the heater on before.
    assert (master_pid, 1229) in [(p, c) for _, p, c in writes], writes[:5]
    return time_written - since


def test_kill_9_of_an_fmpy_master_has_the_guardian_write_0_within_50_ms(card):
    master = fmpy_master(card)
    try:
        master.wait_for("heating")
        killed = time.monotonic()
        master.process.send_signal(signal.SIGKILL)
        assert card.wait_for_note(2.0), "the guardian wrote no note"
        delay = assert_guardian_wrote_zero_last(card, master.process.pid, killed)
        assert delay < DEATH_BOUND, delay
    finally:
        master.kill()


def test_a_master_that_segfaults_after_its_step_leaves_the_heater_to_the_guardian(card):
    master = fmpy_master(card, "--segfault-after", "8")
    try:
        master.wait_for("step 7")
        assert master.process.wait(timeout=10) == -signal.SIGSEGV
        died = time.monotonic()
        assert card.wait_for_note(2.0), "the guardian wrote no note"
        # The death was seen by the test after the fact: the guardian's write comes before it.
        assert assert_guardian_wrote_zero_last(card, master.process.pid, died) < DEATH_BOUND
        assert "the master (process" in card.notes()[0][2]
    finally:
        master.kill()


def test_kill_9_of_the_rust_master_has_the_guardian_write_0_within_50_ms(card, tmp_path):
    example = ROOT / "target" / "release" / "real-time-loop"
    command = [str(example), "--dist", str(DIST), "--out", str(tmp_path / "out"), "--backend", "socket", "--device", card.device, "--allow-root"]
    master = Master(command)
    try:
        # The Rust example's progress bar goes to a terminal only; it heats from its first samples.
        until = time.monotonic() + 30
        while not any(c > 0 for _, _, c in card.da_writes()) and time.monotonic() < until:
            time.sleep(0.05)
        time.sleep(1.0)
        killed = time.monotonic()
        master.process.send_signal(signal.SIGKILL)
        assert card.wait_for_note(2.0), "the guardian wrote no note"
        writes = card.da_writes()
        (_, note_pid, _), = card.notes()
        time_written, pid, code = writes[-1]
        assert (pid, code) == (note_pid, 0) and pid != master.process.pid
        assert time_written - killed < DEATH_BOUND
    finally:
        master.kill()


@pytest.mark.parametrize("mid_sleep", [True, False])
def test_sigstop_has_the_guardian_write_0_and_the_next_step_after_sigcont_is_discarded(card, mid_sleep):
    master = fmpy_master(card)
    try:
        master.wait_for("heating")
        # The next step writes the heater and sleeps to its deadline, 0.1 s after: a stop
        # lands in that sleep (as a debugger's or Ctrl-Z's mostly does), or, sent at once,
        # around the write itself.
        time.sleep(0.05 if mid_sleep else 0.0)
        stopped = time.monotonic()
        master.process.send_signal(signal.SIGSTOP)
        assert card.wait_for_note(TIMEOUT + 1.0), "the guardian wrote no note"
        delay = assert_guardian_wrote_zero_last(card, master.process.pid, stopped)
        assert delay < TIMEOUT + DEATH_BOUND, delay
        guardian_write = card.da_writes()[-1][0]
        time.sleep(0.3)
        master.process.send_signal(signal.SIGCONT)
        line = master.wait_for("step ", within=10)
        while line.split()[2] == "0":
            line = master.wait_for("step ", within=10)
        assert line.split()[2] == "2", "\n".join(master.rest()[-8:])  # fmi2Discard
        lines = master.rest()
        assert any("the guardian took over" in l and "no heartbeat from the FMU" in l for l in lines), "\n".join(lines[-10:])
        # After the guardian's 0: the guardian's 0 again every 0.1 s while it holds; at most
        # one write of the master's own that a stop around it left in flight, followed by a
        # 0 within the hold's period; the FMU's own 0 as it hears of the take-over, which
        # stands the guardian down (its last 0 then); and nothing from terminate and free.
        after = [w for w in card.da_writes() if w[0] > guardian_write]
        guardian_pid = card.da_writes()[-len(after) - 1][1]
        master_pid = master.process.pid
        assert {pid for _, pid, _ in after} <= {guardian_pid, master_pid}, after
        in_flight = [i for i, (_, pid, code) in enumerate(after) if code != 0]
        assert len(in_flight) <= (0 if mid_sleep else 1), after
        for i in in_flight:
            assert after[i][1] == master_pid and after[i + 1][2] == 0 and after[i + 1][0] - after[i][0] < 0.15, after
        assert (master_pid, 0) in [(pid, code) for _, pid, code in after], after
        assert after[-1][2] == 0 and after[-1][1] == guardian_pid, after
        assert all(b[0] - a[0] < 0.15 for a, b in zip(after, after[1:]) if a[1] == guardian_pid), after
    finally:
        master.kill()


def test_a_card_that_dies_under_the_master_ends_its_run_at_once(card):
    # The emulator dies mid-run: the FMU's write fails, its own 0 V write fails, so it asks
    # the guardian to turn the heater off (whose write fails too) and stands it down. The
    # guardian, holding after it acted, must see the FMU's end at once: the failing step,
    # terminate and free take well under the 2 s the FMU waits for a guardian to exit.
    master = fmpy_master(card)
    try:
        master.wait_for("heating")
        card.process.kill()
        card.process.wait()
        killed = time.monotonic()
        line = master.wait_for("step ", within=10)
        while line.split()[2] == "0":
            line = master.wait_for("step ", within=10)
        assert line.split()[2] in ("2", "3"), line
        # The master then terminates (an error, which the script does not catch) and exits.
        master.process.wait(timeout=10)
        assert time.monotonic() - killed < 1.5, time.monotonic() - killed
    finally:
        master.kill()


def test_a_normal_run_has_no_guardian_write_and_ends_with_the_masters_0(card):
    master = fmpy_master(card, "--steps", "30")
    lines = master.rest()
    assert "done" in lines, lines[-10:]
    writes = card.da_writes()
    assert {pid for _, pid, _ in writes} == {master.process.pid}
    assert writes[-1][2] == 0 and card.notes() == []
    # The guardian joined the card (its pid is in no write, and it read nothing either).
    assert {row["pid"] for row in card.rows()} == {master.process.pid}


def test_a_second_master_is_refused_while_the_first_ones_guardian_lives(card):
    first = fmpy_master(card)
    try:
        first.wait_for("heating")
        second = fmpy_master(card)
        second.wait_for("init failed")
        lines = second.rest()
        assert any(f"backend socket: cannot open {card.device}: the card is in use: held by processes {first.process.pid}, " in l for l in lines), lines
        # Even with the first master killed, its guardian holds the card until it has acted.
        first.process.send_signal(signal.SIGKILL)
        first.process.wait()
        assert card.wait_for_note(2.0)
        time.sleep(0.1)
        third = fmpy_master(card, "--steps", "3", "--u", "0.5")
        assert "done" in third.rest(), third.lines[-10:]
    finally:
        first.kill()


def test_an_fmu_without_its_guardian_does_not_open_a_real_card(card, tmp_path):
    stripped = tmp_path / "HwBridge.fmu"
    with zipfile.ZipFile(DIST / "HwBridge.fmu") as source, zipfile.ZipFile(stripped, "w") as target:
        for item in source.infolist():
            if not item.filename.endswith("hw-bridge-guardian"):
                target.writestr(item, source.read(item))
    master = fmpy_master(card, fmu=stripped)
    lines = master.rest()
    assert any("backend socket: the guardian " in l and "hw-bridge-guardian cannot be found" in l and "a real card is not driven without it" in l for l in lines), lines
    assert any(l.startswith("init failed") for l in lines)
    assert card.da_writes()[-1][2] == 0
