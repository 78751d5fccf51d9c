"""The machine link against the I++ DME simulator over a real local TCP socket (and pyserial's loop://):
a full run, an error reply, a dropped connection, a time-out, each resumed from the last completed pass;
operator pauses between sessions and Stop."""

from __future__ import annotations

import socket

import pytest

from freecad_voxinspect.progress import Cancelled
from freecad_voxinspect.scanplan import plan_scan
from freecad_voxinspect.scanplan.link import LinkError, send_program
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
