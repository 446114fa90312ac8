"""A free loopback UDP port for the MAVLink tests (a plain module: importing helpers from a conftest breaks when
another test folder's conftest was imported under the same name first)."""

import socket


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
