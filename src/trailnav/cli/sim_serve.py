"""`trailnav sim serve`: the simulated quadrotor as a PX4 stand-in on MAVLink (like PX4 SITL)."""

from __future__ import annotations

import math
import time
from typing import List, Optional

import typer

from ._app import sim_app


@sim_app.command("serve")
def serve(
    mavlink: List[str] = typer.Option(["udp:127.0.0.1:14540", "udp:127.0.0.1:14550"],
                                      help="Where telemetry goes; repeat for several (PX4 SITL's: 14540 for the "
                                           "offboard API / a companion, 14550 for a ground station). Whoever "
                                           "sends to us is answered too."),
    bind_port: int = typer.Option(0, help="Local UDP port to listen on (0 = any free port; PX4 SITL uses 14580)."),
    bind_host: str = typer.Option("0.0.0.0", help="Local address to listen on."),
    system_id: int = typer.Option(1, help="MAVLink system id of the simulated autopilot."),
    world_seed: Optional[int] = typer.Option(None, help="Fly in a generated forest world (default: flat ground)."),
    failsafe: str = typer.Option("hold", help="On offboard loss: hold (AUTO.LOITER) or land (AUTO.LAND)."),
    duration: float = typer.Option(0.0, help="Stop after this many seconds (0 = until Ctrl-C)."),
    quiet: bool = typer.Option(False, help="No status line every 5 s."),
):
    """Run the quadrotor in real time speaking PX4's MAVLink: modes in PX4's encoding, arming, OFFBOARD only
    with a >2 Hz setpoint stream, failsafe after 0.5 s without setpoints, telemetry at PX4's rates.
    Connect with `trailnav fly --connect udp:127.0.0.1:14540`, MAVSDK (udpin://0.0.0.0:14540 or :14550) or a
    ground station; several at once share the one vehicle."""
    from ..errors import BadInputError
    from ..sim.mavlink_server import MavlinkServer, ServerConfig
    from ..sim.quadrotor import QuadrotorSim
    from ..vehicles.autopilot import AutopilotConfig

    if failsafe not in ("hold", "land"):
        raise BadInputError("--failsafe must be hold or land")
    if not 1 <= system_id <= 255:
        raise BadInputError("--system-id must be 1..255")
    if not (math.isfinite(duration) and duration >= 0):
        raise BadInputError(f"--duration must be >= 0 s (0 = until Ctrl-C), got {duration}")
    if not 0 <= bind_port <= 65535:
        raise BadInputError(f"--bind-port must be 0-65535, got {bind_port}")
    world = None
    if world_seed is not None:
        from ..sim.world import generate_world
        world = generate_world(world_seed)
    sim = QuadrotorSim(world=world, seed=world_seed or 0)
    server = MavlinkServer(sim, ServerConfig(target=tuple(mavlink), bind_host=bind_host, bind_port=bind_port,
                                             system_id=system_id, autopilot=AutopilotConfig(failsafe=failsafe)))
    print(f"PX4 stand-in: system {system_id}, telemetry to {', '.join(f'{h}:{p}' for h, p in server.targets)}, "
          f"listening on UDP {bind_host}:{server.port}. Ctrl-C to stop.", flush=True)
    last = [0.0]

    def status(srv):
        now = time.monotonic()
        if quiet or now - last[0] < 5.0:
            return
        last[0] = now
        s = srv.autopilot.state(odometry=False)
        print(f"t={sim.t:7.1f}s {srv.autopilot.mode:<12} {'armed' if s.armed else 'disarmed':<8} "
              f"pos ENU ({s.position[0]:6.1f}, {s.position[1]:6.1f}, {s.position[2]:5.1f}) "
              f"setpoints {srv.counters['setpoints']}", flush=True)

    try:
        server.run(duration=duration or None, on_tick=status)
    except KeyboardInterrupt:
        pass
    finally:
        server.sock.close()
    print("stopped")
