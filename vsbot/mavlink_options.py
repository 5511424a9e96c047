"""The MAVLink options of the commands that start a firmware: declared, checked, and forwarded.

``vsbot firmware`` takes them (:func:`add_mavlink_arguments`, :func:`link_config`); ``vsbot up`` and
``vsbot demo`` check them before anything starts and pass them on to the firmware they launch
(:func:`mavlink_forward`). The same options serve every vehicle.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from vsbot import arguments as arg
from vsbot.errors import UserError


def add_mavlink_arguments(parser: argparse.ArgumentParser) -> None:
    link = parser.add_argument_group("MAVLink (ground stations: vsbot gcs, MAVProxy, QGroundControl, MAVSDK)")
    link.add_argument("--no-mavlink", action="store_true", help="no MAVLink link (batch runs of a scenario)")
    link.add_argument(
        "--mavlink-host", type=arg.host, default="127.0.0.1", metavar="ADDR", help="address to bind (loopback)"
    )
    link.add_argument(
        "--tcp-port", type=arg.port_or_any, default=5760, metavar="PORT",
        help="TCP server port (default 5760; 0: any free port)",
    )  # fmt: skip
    link.add_argument(
        "--udp-out",
        type=arg.host_port,
        action="append",
        default=[],
        metavar="HOST:PORT",
        help="UDP output (repeatable; default 127.0.0.1:14550 for QGC and 127.0.0.1:14540 for MAVSDK)",
    )
    link.add_argument("--udp-any-local-port", action="store_true", help="send UDP from any free port (tests)")
    link.add_argument(
        "--instance", type=instance, default=0, metavar="N", help="several robots: every port +10 N (default 0)"
    )
    link.add_argument(
        "--sysid", type=arg.vehicle_id, default=1, metavar="ID", help="MAVLink system id (default 1; 1..254, not 245)"
    )
    link.add_argument(
        "--params", type=arg.output_file, default=None, metavar="FILE",
        help="parameter file, kept across restarts (default vsbot-params-wmr-N.json here)",
    )  # fmt: skip
    link.add_argument(
        "--signing-key", type=_signing_key_file, default=None, metavar="FILE",
        help="MAVLink 2 signing key file: 64 hex digits or a passphrase (e.g. 'openssl rand -hex 32 > FILE')",
    )  # fmt: skip
    link.add_argument(
        "--signing-require", type=_link_names, default="", metavar="LINKS",
        help="links whose input must be signed (needs --signing-key): tcp, udp, udp0, udp1 or * (comma-separated)",
    )  # fmt: skip
    link.add_argument(
        "--signing-trust", type=_link_names, default="", metavar="LINKS",
        help="links on which an unsigned SETUP_SIGNING from this machine may set the key (default none: only "
        "one signed with the key in force); a zero key is always refused",
    )  # fmt: skip


def _signing_key_file(text: str) -> Path:
    """argparse type: a key file that holds a usable key (checked again when the link starts)."""
    from firmware.common.mavlink.signing import SigningKeyError, read_key_file

    try:
        read_key_file(Path(text))
    except SigningKeyError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return Path(text)


def _link_names(text: str) -> str:
    """argparse type: comma-separated MAVLink link names, normalised (forwarded as text to the firmware)."""
    from firmware.common.mavlink.signing import SigningKeyError, parse_link_names

    try:
        return ",".join(sorted(parse_link_names(text)))
    except SigningKeyError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def instance(text: str) -> int:
    """``--instance N``: 0..firmware.mavlink.link.MAX_INSTANCE (imported only when given: pymavlink)."""
    from firmware.common.mavlink.link import MAX_INSTANCE

    return arg.whole(0, MAX_INSTANCE, what=f"an instance in 0..{MAX_INSTANCE}")(text)


def link_config(args: argparse.Namespace):
    """The MAVLink links the options ask for; UserError for one that cannot be (a port past 65535 once the
    instance offset is added). ``vsbot up`` and ``vsbot demo`` call it too, before they start anything."""
    from firmware.common.mavlink.link import LinkConfig, UdpTarget
    from firmware.common.mavlink.signing import SigningConfig, parse_link_names

    targets = []
    for index, text in enumerate(args.udp_out):
        host, _, port = text.rpartition(":")  # checked by arguments.host_port
        targets.append(UdpTarget(host, int(port), 0 if args.udp_any_local_port else 18570 + index * 10))
    default_targets = LinkConfig().udp_targets
    if args.udp_any_local_port:
        default_targets = tuple(dataclasses.replace(target, local_port=0) for target in default_targets)
    try:
        signing = SigningConfig(
            key_path=args.signing_key,
            require=parse_link_names(args.signing_require),
            trust=parse_link_names(args.signing_trust),
        )
        config = LinkConfig(
            host=args.mavlink_host,
            tcp_port=args.tcp_port,
            udp_targets=tuple(targets) if args.udp_out else default_targets,
            instance=args.instance,
            sysid=args.sysid,
            signing=signing,
        )
    except ValueError as error:
        raise UserError(str(error)) from None
    _check_ports(config)
    return config


def _check_ports(config) -> None:
    """Every port of ``config`` with its instance offset is a port (at most 65535)."""
    ports = [("--tcp-port", config.port(config.tcp_port or 0))]
    for target in config.udp_targets:
        ports.append(("--udp-out", config.port(target.port, target.instance_step)))
        ports.append(("the UDP output's local port", config.port(target.local_port, target.instance_step)))
    for what, port in ports:
        if port > arg.PORT_MAX:
            raise UserError(
                f"{what} with --instance {config.instance} is port {port}, above {arg.PORT_MAX}: "
                "choose a lower port or instance"
            )


MAVLINK_OPTIONS = (
    ("mavlink_host", "--mavlink-host"), ("tcp_port", "--tcp-port"), ("instance", "--instance"),
    ("sysid", "--sysid"), ("params", "--params"), ("signing_key", "--signing-key"),
    ("signing_require", "--signing-require"), ("signing_trust", "--signing-trust"),
)  # fmt: skip


def mavlink_forward(args: argparse.Namespace) -> list[str]:
    """The MAVLink options of ``vsbot up`` as ``vsbot firmware`` takes them."""
    forwarded = []
    for name, flag in MAVLINK_OPTIONS:
        value = getattr(args, name, None)
        if value not in (None, ""):
            forwarded += [flag, str(value)]
    for target in args.udp_out:
        forwarded += ["--udp-out", target]
    if getattr(args, "can_log_format", None):
        forwarded += ["--can-log-format", args.can_log_format]
    for name in ("no_mavlink", "udp_any_local_port"):
        if getattr(args, name, False):
            forwarded.append("--" + name.replace("_", "-"))
    return forwarded
