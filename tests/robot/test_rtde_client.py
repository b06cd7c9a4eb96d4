"""Our RTDE client against the emulator's RTDE server, over real loopback sockets."""
from __future__ import annotations

import socket

import pytest

from compiler.errors import RobotError
from compiler.robot import rtde_protocol as rp
from compiler.robot.rtde_client import DataPackage, RTDEClient, UnknownFieldError
from compiler.robot.secondary import send_program

from .conftest import endpoint_of


@pytest.fixture
def endpoint(make_emulator):
    return endpoint_of(make_emulator())


def packages(client: RTDEClient, n: int) -> list[dict]:
    got: list[dict] = []
    while len(got) < n:
        got += [m.values for m in client.receive() if isinstance(m, DataPackage)]
    return got


def test_handshake_reports_the_controller_version(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as client:
        assert client.controller_version == (5, 15, 0, 0)


def test_unknown_output_name_is_a_clear_error(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as client:
        with pytest.raises(UnknownFieldError) as info:
            client.setup_outputs(("timestamp", "actual_tcp_pose", "output_int_register_48"), 125.0)
    assert info.value.names == ("actual_tcp_pose", "output_int_register_48")
    assert "actual_tcp_pose, output_int_register_48 (NOT_FOUND)" in info.value.message


def test_packages_come_at_the_requested_frequency_in_controller_time(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as client:
        recipe = client.setup_outputs(("timestamp", "actual_q", "output_int_register_47", "runtime_state"), 125.0)
        assert recipe.types == ("DOUBLE", "VECTOR6D", "INT32", "UINT32")
        client.start()
        got = packages(client, 30)
    steps = [b["timestamp"] - a["timestamp"] for a, b in zip(got, got[1:])]
    assert steps == pytest.approx([0.008] * len(steps), abs=1e-9)
    assert all(len(p["actual_q"]) == 6 and p["runtime_state"] == 1 for p in got)


def test_frequency_above_500_hz_is_refused(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as client:
        with pytest.raises(RobotError, match="refused the output recipe at 1000 Hz"):
            client.setup_outputs(("timestamp",), 1000.0)


def test_start_without_a_recipe_is_refused(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as client:
        with pytest.raises(RobotError, match="refused to start"):
            client.start()


def test_inputs_taken_by_another_client_are_in_use(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as first, \
            RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as second:
        recipe = first.setup_inputs(("input_int_register_24",))
        first.send_inputs(recipe, {"input_int_register_24": 7})
        with pytest.raises(RobotError, match="already used by another client: input_int_register_24"):
            second.setup_inputs(("input_int_register_24",))
        with pytest.raises(UnknownFieldError, match="speed_slider_typo"):
            second.setup_inputs(("speed_slider_typo",))


def test_pause_stops_and_start_resumes(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as client:
        client.setup_outputs(("timestamp",), 500.0)
        client.start()
        packages(client, 5)
        client.pause()
        client.start()
        assert packages(client, 5)


def test_compile_error_arrives_as_a_text_message(endpoint):
    with RTDEClient(endpoint.host, endpoint.rtde, timeout_s=5.0) as client:
        client.setup_outputs(("timestamp",), 125.0)
        client.start()
        send_program(endpoint.host, "def broken():\n  x = = 1\nend\n", endpoint.secondary)
        texts: list[rp.TextMessage] = []
        while not texts:
            texts = [m for m in client.receive() if isinstance(m, rp.TextMessage)]
    assert texts[0].level == rp.MessageLevel.ERROR
    assert "compile error in broken" in texts[0].message
    assert endpoint.dashboard_command("programState") == "STOPPED broken"


def test_connecting_to_a_closed_port_names_the_service():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(RobotError, match=f"cannot connect to the RTDE interface at 127.0.0.1:{port}"):
        RTDEClient("127.0.0.1", port, timeout_s=2.0).connect()


def test_a_silent_controller_times_out_with_a_clear_error():
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]
        client = RTDEClient("127.0.0.1", port, timeout_s=0.3)
        with pytest.raises(RobotError, match=f"no RTDE data from 127.0.0.1:{port} for 0.3 s"):
            client.connect()
        client.close()
