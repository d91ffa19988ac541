"""The command client: resent until its ACK, matched by command id, one in
flight per id, confirmation counting the transmissions, IN_PROGRESS, give-up after 3 retries."""

from __future__ import annotations

from companion.link.commands import CommandClient, CommandWork

ACCEPTED, DENIED, IN_PROGRESS = 0, 2, 5
SET_INTERVAL, SET_MODE, ARM = 511, 176, 400


def _client() -> tuple[CommandClient, list[tuple[int, int, tuple[float, ...]]]]:
    sent: list[tuple[int, int, tuple[float, ...]]] = []
    return CommandClient(lambda c, conf, p: sent.append((c, conf, p))), sent


def test_a_lost_command_is_resent_with_the_confirmation_counting_until_its_ack() -> None:
    cc, sent = _client()
    done: list[CommandWork] = []
    cc.submit(ARM, (1,), 0.0, done.append)
    cc.poll(0.49)
    assert len(sent) == 1 and sent[0][1] == 0
    cc.poll(0.5)  # MAVSDK's 0.5 s timeout
    cc.poll(1.0)
    assert [s[1] for s in sent] == [0, 1, 2]
    assert cc.on_ack(ARM, ACCEPTED, 1.2) is not None
    assert done and done[0].result == ACCEPTED and done[0].attempts == 3
    assert cc.summary() == {"transmissions": 3, "resends": 2, "timeouts": 0, "unmatched_acks": 0, "in_flight": 0}


def test_acks_are_matched_by_command_id_and_one_per_id_is_in_flight() -> None:
    cc, sent = _client()
    results: dict[tuple[float, ...], int | None] = {}
    for mid in (331.0, 105.0, 375.0):
        cc.submit(SET_INTERVAL, (mid, 4000.0), 0.0, lambda w: results.update({w.params[:1]: w.result}))
    cc.submit(SET_MODE, (1, 6), 0.0)
    assert [s[2][0] for s in sent] == [331.0, 1.0]  # the second and third intervals wait their turn
    assert cc.on_ack(ARM, ACCEPTED, 0.1) is None and cc.unmatched_acks == 1  # nothing of that id in flight
    cc.on_ack(SET_MODE, ACCEPTED, 0.1)
    assert results == {}  # the mode's ACK does not answer an interval request
    cc.on_ack(SET_INTERVAL, ACCEPTED, 0.2)  # ODOMETRY's; the next one goes out at once
    assert sent[-1][2][0] == 105.0
    cc.on_ack(SET_INTERVAL, DENIED, 0.3)
    cc.on_ack(SET_INTERVAL, ACCEPTED, 0.4)
    assert results == {(331.0,): ACCEPTED, (105.0,): DENIED, (375.0,): ACCEPTED}


def test_in_progress_extends_the_deadline_and_silence_ends_in_a_timeout() -> None:
    cc, sent = _client()
    done: list[CommandWork] = []
    cc.submit(ARM, (1,), 0.0, done.append)
    cc.on_ack(ARM, IN_PROGRESS, 0.1, progress=40)
    cc.poll(1.0)  # within retries x timeout = 1.5 s of the IN_PROGRESS: no resend
    assert len(sent) == 1 and not done
    for t in (1.6, 2.1, 2.6, 3.1):
        cc.poll(t)
    assert len(sent) == 4 and done and done[0].result is None and cc.timeouts == 1  # 3 retries, then given up


def test_a_repeat_of_a_command_in_flight_is_dropped() -> None:
    cc, sent = _client()
    assert cc.submit(SET_MODE, (1, 6), 0.0) is not None
    assert cc.submit(SET_MODE, (1, 6), 0.2) is None  # the state machine asking again: no pile-up
    assert cc.submit(SET_MODE, (1, 4, 6), 0.2) is not None  # another mode queues behind it
    assert len(sent) == 1


def test_parameter_reads_and_sets_are_resent_until_their_param_value() -> None:
    from companion.link.param_client import ParamClient, ParamWork

    reads: list[str] = []
    sets: list[tuple[str, float, int]] = []
    pc = ParamClient(reads.append, lambda n, v, t: sets.append((n, v, t)))
    done: list[ParamWork] = []
    pc.read("MC_ROLLRATE_P", 0.0, done.append)
    pc.read("PWM_MAIN_TIM0", 0.0, done.append)  # a name this autopilot lacks: never answered
    pc.set("COM_OF_LOSS_T", 0.5, 9, 0.0, done.append)
    pc.poll(0.5)  # the first transmissions were lost: all three go again
    assert reads == ["MC_ROLLRATE_P", "PWM_MAIN_TIM0"] * 2 and len(sets) == 2
    assert pc.on_value("OTHER", 1.0, 9) is None  # not asked for
    assert pc.on_value("MC_ROLLRATE_P", 0.4, 9) is not None
    assert pc.on_value("COM_OF_LOSS_T", 0.5, 9) is not None  # the echo ends the set
    for t in (1.0, 1.5, 2.0):
        pc.poll(t)
    assert [(w.name, w.value) for w in done] == [("MC_ROLLRATE_P", 0.4), ("COM_OF_LOSS_T", 0.5),
                                                ("PWM_MAIN_TIM0", None)]
    assert pc.summary() == {"transmissions": 8, "resends": 5, "unanswered": ["PWM_MAIN_TIM0"], "in_flight": 0}
