"""The machine link against the I++ DME simulator over a real local TCP socket (and pyserial's loop://):
a full run, an error reply, a dropped connection, a time-out, each resumed from the last completed pass;
operator pauses between sessions and Stop."""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.common.progress import Cancelled
from freecad_voxinspect.scanplan import plan_scan
from freecad_voxinspect.scanplan.link import LinkError, ResumeState, send_program
from freecad_voxinspect.scanplan.machine import CMM
from freecad_voxinspect.scanplan.program import DmeProgram, dme_program, parse_command
from freecad_voxinspect.scanplan.simulator import DmeSimulator


@pytest.fixture(scope="module")
def program(part_nominal):
    return dme_program(plan_scan(part_nominal("gauge_block"), 2, samples=2000))


def _mid_unit(program: DmeProgram) -> int:
    """1-based number of a command in the middle of a sweep (the ScannerOn of the third pass unit)."""
    a, _b = program.units[2]
    assert program.commands[a + 4] == "ScannerOn()"
    return a + 4 + 1


def _check_resumed(sim: DmeSimulator, program: DmeProgram, err: LinkError, fail_number: int) -> None:
    """After a failure at command ``fail_number`` and a resume, every command ran once in order before the
    failure, and the second connection ran the preamble, then everything from the resume point."""
    first_run = sim.executed[:err.completed]
    assert first_run == list(program.commands[:err.completed])
    second = sim.executed[err.completed:]
    pre = [program.commands[i] for i in program.prelude(err.resume_at)]
    assert second[:len(pre)] == pre
    assert second[len(pre):] == list(program.commands[err.resume_at:])
    assert err.resume_at <= err.completed < fail_number
    assert sim.connections == 2


def test_full_run_over_a_local_socket(program):
    with DmeSimulator() as sim:
        assert sim.url.startswith("socket://127.0.0.1:")
        fractions = []
        result = send_program(sim.url, program, progress=lambda f, s: fractions.append(f))
    assert result.completed == result.total == len(program.commands)
    assert sim.executed == list(program.commands)
    assert [parse_command(ln)[0] for ln in sim.received] == [f"{i:05d}" for i in range(1, len(program.commands) + 1)]
    assert len(sim.scanned) == sum(1 for c in program.commands if c == "ScannerOn()")
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


def test_error_reply_stops_and_resumes_at_the_start_of_the_pass(program):
    k = _mid_unit(program)
    with DmeSimulator(error_at=k) as sim:
        with pytest.raises(LinkError) as info:
            send_program(sim.url, program)
        err = info.value
        assert err.kind == "error" and "Simulated machine error" in str(err) and err.reply.startswith(f"{k:05d} !")
        assert err.completed == k - 1
        assert err.resume_at == program.units[2][0]
        result = send_program(sim.url, program, start=err.resume_at)
    assert result.completed == len(program.commands)
    _check_resumed(sim, program, err, k)


def test_dropped_connection_is_resumed(program):
    k = _mid_unit(program) + 1  # lost during the sweep GoTo
    with DmeSimulator(drop_at=k) as sim:
        with pytest.raises(LinkError) as info:
            send_program(sim.url, program)
        err = info.value
        assert err.kind == "connection" and err.completed == k - 1
        send_program(sim.url, program, start=err.resume_at)
    _check_resumed(sim, program, err, k)


def test_silent_machine_times_out_and_is_resumed(program):
    k = len(program.commands) - 3
    with DmeSimulator(silent_at=k) as sim:
        with pytest.raises(LinkError) as info:
            send_program(sim.url, program, timeout=0.3)
        err = info.value
        assert err.kind == "timeout" and "acknowledge" in str(err) and err.completed == k - 1
        result = send_program(sim.url, program, start=err.resume_at, timeout=0.3)
    assert result.completed == len(program.commands)
    _check_resumed(sim, program, err, k)


def test_loop_url_echo_is_not_an_acknowledge(program):
    # pyserial's loop:// sends our own line back: a link that mistook it for a reply would run on
    with pytest.raises(LinkError) as info:
        send_program("loop://", program, timeout=0.2)
    assert info.value.kind == "timeout" and info.value.completed == 0 and "00001 StartSession()" in str(info.value)


def test_refused_connection_is_a_link_error(program):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there any more
    with pytest.raises(LinkError) as info:
        send_program(f"socket://127.0.0.1:{port}", program, timeout=0.5)
    assert info.value.kind == "connection" and info.value.completed == 0


@pytest.mark.parametrize("url", ["", "socket://", "socket://127.0.0.1", "socket://127.0.0.1:99999",
                                 "socket://:1294"])
def test_malformed_socket_url_is_a_clear_link_error(program, url):
    with pytest.raises(LinkError, match="socket://HOST:PORT") as info:
        send_program(url, program, timeout=0.5)
    assert info.value.kind == "connection" and info.value.completed == info.value.resume_at == 0


def test_machine_refuses_a_move_outside_its_strokes():
    program = DmeProgram(commands=("StartSession()", "GoTo(X(100), Y(100), Z(100))", "GoTo(X(5000))",
                                   "EndSession()"), sessions=((0, 3),), units=(), labels=(1,))
    with DmeSimulator() as sim:
        with pytest.raises(LinkError, match="strokes") as info:
            send_program(sim.url, program)
    assert info.value.completed == 2 and sim.executed == list(program.commands[:2])


def test_operator_pause_between_sessions_and_stop(program):
    calls = []
    with DmeSimulator() as sim:
        send_program(sim.url, program, before_session=lambda k, rank: calls.append((k, rank)))
    assert calls == [(k, program.labels[k]) for k in range(1, len(program.sessions))]

    def stop(k, rank):
        raise Cancelled("operator pressed Stop")

    with DmeSimulator() as sim:
        with pytest.raises(Cancelled) as info:
            send_program(sim.url, program, before_session=stop)
        second = program.sessions[1][0]
        assert info.value.completed == second == len(sim.executed)
        result = send_program(sim.url, program, start=info.value.resume_at)
    assert info.value.resume_at == second and result.completed == len(program.commands)
    assert sim.executed == list(program.commands)


# ------------------------------------------------------------------------------------------ issue 16 item 8
@pytest.mark.parametrize("period", [0.2, 0.001])
def test_repeated_acknowledge_does_not_extend_the_timeout(program, period):
    # a server that acknowledges the 3rd command again and again (every 0.2 s, or a flood) and never completes it:
    # the deadline is fixed when the command is sent, so a 1 s timeout returns within 1.5 s (it took 40 s)
    with DmeSimulator(ack_forever_at=3, ack_period=period, ack_repeats=int(6.0 / period)) as sim:
        t0 = time.monotonic()
        with pytest.raises(LinkError) as info:
            send_program(sim.url, program, timeout=1.0)
        elapsed = time.monotonic() - t0
        assert sim.acks_sent >= 2
    err = info.value
    assert err.kind == "timeout" and "00003" in str(err) and "complete" in str(err)
    assert elapsed < 1.5, f"a 1 s timeout returned after {elapsed:.1f} s"
    assert err.completed == 2 and err.resume_at == 0  # failed in the preamble: the session restarts


def test_emergency_stop_event_stops_the_run_and_names_the_command(program):
    k = _mid_unit(program)
    with DmeSimulator(event_at=k) as sim:
        with pytest.raises(LinkError) as info:
            send_program(sim.url, program)
        err = info.value
        assert err.kind == "error" and "Emergency stop" in str(err) and "severity 3" in str(err)
        assert f"{k:05d} {program.commands[k - 1]}" in str(err) and err.reply.startswith("E0000 !")
        assert err.completed == k - 1 and err.resume_at == program.units[2][0]
        result = send_program(sim.url, program, start=err.resume_at)
    assert result.completed == len(program.commands)
    _check_resumed(sim, program, err, k)


def test_error_event_on_the_last_command_is_not_a_success(program):
    n = len(program.commands)
    with DmeSimulator(event_at=n) as sim:
        with pytest.raises(LinkError, match="Emergency stop") as info:
            send_program(sim.url, program)
    assert info.value.completed == n - 1 and "EndSession()" in str(info.value)


def test_warning_event_is_reported_and_the_run_goes_on(program):
    with DmeSimulator(event_at=7, event=(1, 512, "No daemons are active")) as sim:
        result = send_program(sim.url, program)
    assert result.completed == len(program.commands) and sim.executed == list(program.commands)
    assert len(result.warnings) == 1 and "No daemons are active" in result.warnings[0]
    assert result.warnings[0].startswith("00007 ")


def test_failed_reconnect_during_the_preamble_keeps_the_resume_point(program, tmp_path):
    k = _mid_unit(program)
    path = tmp_path / "plan.dme.resume.json"
    state = ResumeState.new(program, path)
    with DmeSimulator(error_at=k, drop_at=k + 2) as sim:  # the resume's connection drops at ClearAllErrors
        with pytest.raises(LinkError) as first:
            send_program(sim.url, program, state=state)
        resume = first.value.resume_at
        assert resume == program.units[2][0] and first.value.completed == k - 1
        assert json.loads(path.read_text())["resume_at"] == resume
        with pytest.raises(LinkError) as second:
            send_program(sim.url, program, start=resume, state=state)
        assert second.value.kind == "connection"
        assert second.value.resume_at == resume, "the resume point was lost in the preamble replay"
        saved = json.loads(path.read_text())
        assert saved["resume_at"] == resume and saved["completed"] == k - 1 and saved["status"] == "connection"
        again = ResumeState.load(path, program)
        assert again.resume_at == resume
        result = send_program(sim.url, program, start=again.resume_at, state=again)
    assert result.completed == len(program.commands)
    assert json.loads(path.read_text())["status"] == "complete"
    # every finished pass ran exactly once: the third connection replays the preamble, then goes on at the pass
    third = sim.executed[-(len(program.commands) - resume + len(program.prelude(resume))):]
    pre = [program.commands[i] for i in program.prelude(resume)]
    assert third == pre + list(program.commands[resume:])
    sweeps = [c for c in sim.executed if c == "ScannerOn()"]
    assert len(sweeps) == sum(1 for c in program.commands if c == "ScannerOn()")  # the refused one never ran


def test_stop_during_the_preamble_replay_keeps_the_resume_point(program):
    resume = program.units[3][0]

    def stop(fraction, stage):
        if stage.startswith("00002 "):
            raise Cancelled("operator pressed Stop")

    with DmeSimulator() as sim:
        with pytest.raises(Cancelled) as info:
            send_program(sim.url, program, start=resume, progress=stop)
    assert info.value.resume_at == resume and info.value.completed == resume


def test_resume_state_refuses_another_program(program, tmp_path):
    path = tmp_path / "s.json"
    ResumeState.new(program, path).save()
    other = DmeProgram(commands=("StartSession()", "EndSession()"), sessions=((0, 1),), units=(), labels=(1,))
    with pytest.raises(VoxInspectError, match="another program"):
        ResumeState.load(path, other)
    doc = json.loads(path.read_text())
    doc["resume_at"] = program.units[1][0] + 4  # edited by hand into the middle of a pass
    path.write_text(json.dumps(doc))
    assert ResumeState.load(path, program).resume_at == program.units[1][0]
    doc["resume_at"] = -1
    path.write_text(json.dumps(doc))
    with pytest.raises(VoxInspectError, match="resume_at"):
        ResumeState.load(path, program)
    path.write_text("{not json")
    with pytest.raises(VoxInspectError, match="s.json"):
        ResumeState.load(path, program)


def test_absurd_speed_in_the_program_keeps_the_deadline_bounded_or_is_refused():
    slow = DmeProgram(commands=("StartSession()", "SetProp(Tool.GoToPar.Speed(1e-300))", "GoTo(X(1), Y(1), Z(1))",
                                "GoTo(X(500))", "EndSession()"), sessions=((0, 4),), units=(), labels=(1,))
    from freecad_voxinspect.scanplan.link import MAX_COMMAND_S, expected_durations

    assert max(expected_durations(slow, CMM())) == MAX_COMMAND_S
    broken = DmeProgram(commands=("StartSession()", "GoTo(X(1-2))", "EndSession()"), sessions=((0, 2),), units=(),
                        labels=(1,))
    with DmeSimulator() as sim:
        with pytest.raises(VoxInspectError, match=r"00002 GoTo\(X\(1-2\)\)"):
            send_program(sim.url, broken)
        assert sim.connections == 0  # refused before anything was sent


def test_endless_line_from_the_machine_is_a_link_error(program):
    # a server that streams bytes without a line end: the link stops at MAX_LINE bytes instead of growing forever
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(5.0)
    stop = threading.Event()

    def serve():
        try:
            conn, _ = server.accept()
        except OSError:
            return
        with conn:
            for _ in range(200):  # at most 200 × 1 KiB, 10 s
                if stop.is_set():
                    return
                try:
                    conn.sendall(b"x" * 1024)
                except OSError:
                    return
                time.sleep(0.001)
            stop.wait(10.0)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        with pytest.raises(LinkError) as info:
            send_program(f"socket://127.0.0.1:{server.getsockname()[1]}", program, timeout=5.0)
    finally:
        stop.set()
        t.join(5.0)
        server.close()
    assert info.value.kind == "connection" and "longer than" in str(info.value) and "00001" in str(info.value)


class _Scripted:
    """A one-connection I++ DME server on 127.0.0.1 answering every line with ``reply(tag, line) -> [lines]``
    (bounded: one connection, at most 10 s, stops when the test ends)."""

    def __init__(self, reply):
        self.reply, self.stop = reply, threading.Event()
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.server.settimeout(5.0)
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5.0)
        self.server.close()

    def _serve(self):
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        end = time.monotonic() + 10.0
        buf = b""
        with conn:
            conn.settimeout(0.05)
            while not self.stop.is_set() and time.monotonic() < end:
                try:
                    chunk = conn.recv(4096)
                except socket.timeout:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    raw, buf = buf.split(b"\n", 1)
                    line = raw.decode("ascii").strip()
                    try:
                        conn.sendall("".join(r + "\r\n" for r in self.reply(line[:5], line)).encode("ascii"))
                    except OSError:
                        return


@pytest.mark.parametrize("bad, stops", [
    ('00001 ! Error(3, 0008, "Parser", "Protocol error")', True),  # an error for an earlier tag
    ("{tag} ! something went wrong", True),  # unparsable error text: taken as severity 9
    ('{tag} ! Error(9, 0503, "Ctl", "Controller communications failure")', True),
    ('{tag} ! Error(0, 0000, "cause", "Buffer full")', False),  # info only
])
def test_error_replies_of_severity_2_or_more_stop_whatever_their_tag(bad, stops):
    program = DmeProgram(commands=("StartSession()", "ClearAllErrors()", "GoTo(X(100), Y(100), Z(100))",
                                   "EndSession()"), sessions=((0, 3),), units=(), labels=(1,))

    def reply(tag, line):
        extra = [bad.format(tag=tag)] if tag == "00003" else []
        return [f"{tag} &", *extra, f"{tag} %"]

    with _Scripted(reply) as server:
        if not stops:
            result = send_program(server.url, program, timeout=2.0)
            assert result.completed == 4 and len(result.warnings) == 1 and "Buffer full" in result.warnings[0]
            return
        with pytest.raises(LinkError) as info:
            send_program(server.url, program, timeout=2.0)
    assert info.value.kind == "error" and info.value.completed == 2 and "00003 GoTo(" in str(info.value)
