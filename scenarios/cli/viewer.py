"""The viewers a ``dobdrive`` command opens or serves: ``--web``'s ports, serving the web viewer until Ctrl-C,
whether a display is there, and a path as a printed hint quotes it (the CLI layer)."""

from __future__ import annotations

import os
import sys

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios.cli.exits import EXIT_OUTPUT_FAILED, interrupted_status

__all__ = ["web_ports", "serve_until_interrupted", "has_display", "shell_quote"]


def web_ports(args) -> tuple[int, int] | None:
    """The ports ``--web`` serves on (a free one for 0), checked free on 127.0.0.1; None without ``--web``.

    Sets ``args.web_ports`` for the command that serves.  Bad input (one line, exit 2): a port option without
    ``--web``, a port in use, the same port twice."""
    if not args.web:
        for name in ("web_port", "grpc_port"):
            if getattr(args, name) is not None:
                raise ScenarioError(f"{name}: serves the web viewer; give --web as well")
        args.web_ports = None
        return None
    from dobdrive.scenarios.output.recording import GRPC_PORT, WEB_PORT, free_port, port_in_use

    ports = []
    for name, default in (("web_port", WEB_PORT), ("grpc_port", GRPC_PORT)):
        port = getattr(args, name)
        port = default if port is None else port
        if port == 0:
            port = free_port()
            while port in ports:
                port = free_port()
        elif port_in_use(port):
            raise ScenarioError(f"{name}: port {port} is in use on 127.0.0.1; give another with "
                                f"--{name.replace('_', '-')} PORT (0: a free one)")
        ports.append(port)
    if ports[0] == ports[1]:
        raise ScenarioError(f"grpc_port: must differ from web_port (both {ports[0]})")
    args.web_ports = tuple(ports)
    return args.web_ports


def serve_until_interrupted(server, address: tuple[int, int], what: str) -> int:
    """Keep the web viewer up until Ctrl-C (130) or SIGTERM (143); 3 if its server ends by itself."""
    import time

    from dobdrive.scenarios.output.recording import stop_receiver, web_url

    print(f"web: {what} at {web_url(*address)}; serving until Ctrl-C", file=sys.stderr, flush=True)
    try:
        while server.poll() is None:
            time.sleep(0.2)
    except KeyboardInterrupt:
        stop_receiver(server, settle_s=0.0)
        print("dobdrive: interrupted (the web viewer is stopped)", file=sys.stderr)
        return interrupted_status()
    print(f"dobdrive: web: rerun's web server ended by itself (status {server.returncode})", file=sys.stderr)
    return EXIT_OUTPUT_FAILED


def has_display() -> bool:
    """Whether a native window can open here (``DISPLAY`` or ``WAYLAND_DISPLAY`` is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def shell_quote(path) -> str:
    """A path as a shell wants it in a printed hint (``dobdrive view 'my runs/x.rrd'``)."""
    import shlex

    return shlex.quote(str(path))
