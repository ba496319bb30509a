"""``quadswarm router`` / ``python -m companion.peers.router``: a Zenoh router, run
through eclipse-zenoh's own router mode (the same library the companions use; a
``zenohd`` where one is installed does the same job).

Companions in client mode connect to it (``zenoh.mode: client``,
``zenoh.connect: [tcp/HOST:7447]``, or ``--zenoh-mode client --zenoh-connect ...``)
and it routes their peer states and liveliness tokens; routers mesh with
``--connect`` to each other. It listens on loopback unless told otherwise
(``--listen tcp/0.0.0.0:7447``, or ``listen/endpoints`` in ``--config``).
``--config`` is Zenoh's own JSON5 config (user/password, TLS); ``--listen`` and
``--connect`` override its endpoints. Multicast scouting is off unless the
config turns it on: routers and clients find each other at the given endpoints.

Logs one line when listening and one per session that joins or leaves; a bad
config, a bad endpoint or a taken port is one line and exit 2; SIGINT/SIGTERM
close the session and exit 0.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import signal
import sys
import threading

log = logging.getLogger("companion.peers.router")

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
EXIT_OK, EXIT_BAD_INPUT = 0, 2
HELP = "run a Zenoh router: companions on other hosts connect to it in client mode; routers mesh"
DESCRIPTION = (
    "A Zenoh router (eclipse-zenoh's router mode). Companions connect to it with "
    "'--zenoh-mode client --zenoh-connect tcp/HOST:7447' (or zenoh.mode/connect in the mission); "
    "routers mesh with --connect. Listens on loopback unless told otherwise. --config is Zenoh's "
    "own JSON5 config (user/password, TLS); --listen/--connect override its endpoints. "
    "Exit 0 on SIGINT/SIGTERM, 2 on a bad config, endpoint or taken port.")


class RouterError(ValueError):
    """A bad config file, endpoint or taken port: one line for the user."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help=f"Zenoh endpoint to listen on (repeatable; default {DEFAULT_LISTEN}, "
                        "loopback: name an interface's address, or tcp/0.0.0.0:7447, to serve other hosts)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="another router to mesh with, e.g. tcp/192.168.1.11:7447 (repeatable)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="Zenoh JSON5 config (transport/auth/usrpwd, TLS under transport/link/tls); "
                        "--listen/--connect override its endpoints")


def _shorten(exc: Exception, position: bool = False) -> str:
    """Zenoh's message in one line: its own text without source locations, with the
    file position (``position``) where it names one."""
    text = str(exc).strip()
    where = re.search(r"line: (\d+), column: (\d+)", text) or re.match(r"\s*--> (\d+):(\d+)", text)
    msg = re.search(r'msg: "(.*?)(?: at /[^"]*)?"', text, re.S)
    if msg:
        text = msg.group(1)
    elif "\n" in text:  # a JSON5 syntax error: '--> 1:1 | ... = expected ...'
        text = next((ln.strip(" =") for ln in text.splitlines() if ln.strip().startswith("=")), text)
    text = " ".join(text.split(" at /")[0].split()).rstrip(".] ")
    return f"{text} (line {where.group(1)}, column {where.group(2)})" if where and position else text


def config(listen=None, connect=None, config_file=None):
    """The router's zenoh.Config: the file's (if any), router mode, the endpoints given; with
    neither --listen nor the file's own listen endpoints, loopback (:data:`DEFAULT_LISTEN`)."""
    import zenoh
    try:
        cfg = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    except Exception as exc:  # noqa: BLE001 - zenoh raises ZError for unreadable/invalid files
        raise RouterError(f"router: --config {config_file}: {_shorten(exc, position=True)}") from None
    defaults = zenoh.Config()
    try:
        cfg.insert_json5("mode", json.dumps("router"))
        if config_file is None or cfg.get_json("scouting/multicast/enabled") == \
                defaults.get_json("scouting/multicast/enabled"):
            cfg.insert_json5("scouting/multicast/enabled", "false")
        if listen:
            cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
        elif cfg.get_json("listen/endpoints") == defaults.get_json("listen/endpoints"):
            cfg.insert_json5("listen/endpoints", json.dumps([DEFAULT_LISTEN]))  # never every address by default
        if connect:
            cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except Exception as exc:  # noqa: BLE001 - a malformed endpoint
        raise RouterError(f"router: bad endpoint in {list(listen or []) + list(connect or [])}: "
                          f"{_shorten(exc)}") from None
    return cfg


def _endpoints(cfg, key: str) -> list:
    value = json.loads(cfg.get_json(f"{key}/endpoints"))
    return value.get("router", []) if isinstance(value, dict) else list(value or [])


class Router:
    """An open router session; :meth:`close` ends it."""

    def __init__(self, listen=None, connect=None, config_file=None):
        import zenoh
        cfg = config(listen, connect, config_file)
        self.listen, self.connect = _endpoints(cfg, "listen"), _endpoints(cfg, "connect")
        try:
            self.session = zenoh.open(cfg)
        except Exception as exc:  # noqa: BLE001 - a taken port, an unreachable interface, TLS files
            raise RouterError(f"router: cannot listen on {', '.join(self.listen)}: {_shorten(exc)}") from None
        try:
            self._links = self.session.info.declare_link_events_listener(self._on_link)
        except Exception:  # noqa: BLE001
            self.session.close()
            raise

    @property
    def zid(self) -> str:
        return str(self.session.info.zid())

    def _on_link(self, event) -> None:  # zenoh's thread: log only
        try:
            link = event.link
            who = f" as {link.auth_identifier}" if getattr(link, "auth_identifier", None) else ""
            log.info("router: %s %s (%s -> %s%s)", "link up" if "PUT" in str(event.kind) else "link down",
                     link.zid, link.dst, link.src, who)
        except Exception:  # noqa: BLE001 - logging must never take the router down
            log.info("router: link event %s", event.kind)

    def close(self) -> None:
        try:
            self._links.undeclare()
        except Exception:  # noqa: BLE001
            pass
        self.session.close()


def run(args) -> int:
    """Serve until SIGINT/SIGTERM; the exit code."""
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            router = Router(args.listen, args.connect, args.config)
        except RouterError as exc:
            print(exc, file=sys.stderr)
            return EXIT_BAD_INPUT
        log.info("router %s listening on %s%s", router.zid, ", ".join(router.listen),
                 f"; connecting to {', '.join(router.connect)}" if router.connect else "")
        try:
            while not stop.wait(0.5):
                pass
        finally:
            router.close()
        log.info("router: stopped")
        return EXIT_OK
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m companion.peers.router", description=DESCRIPTION)
    add_arguments(p)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
