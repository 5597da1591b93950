"""`keytween serve`: keytween studio, a local web app for generating and editing motions."""

from __future__ import annotations

import argparse


def register(commands: argparse._SubParsersAction) -> None:
    """Add the serve subcommand."""
    parser = commands.add_parser(
        "serve",
        help="keytween studio: a local web page to generate, view and edit motions",
        description="Serve keytween studio on http://HOST:PORT/: a prompt, keyframes posed joint by joint (IK), "
        "taken from library motions or loaded from JSON, a dope sheet with undo, generation with progress, a 3D "
        "viewer, editing and downloads. The HTTP API is documented at /docs (offline), its spec at /openapi.json.",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine)")
    parser.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    parser.add_argument(
        "--model",
        help="model folder, checkpoint or run folder, or a shipped model: default, procedural (default: default)",
    )
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    parser.add_argument(
        "--results",
        default="studio-results",
        metavar="DIR",
        help="folder for results and uploads (default ./studio-results)",
    )
    parser.add_argument("--queue", type=int, default=8, help="most jobs that may wait (default 8)")
    parser.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a host name the studio also answers to (repeatable), e.g. this machine's name when "
        "--host 0.0.0.0; requests naming any other Host are refused (DNS rebinding)",
    )
    parser.add_argument(
        "--quota-mb",
        type=float,
        default=2048,
        metavar="MB",
        help="most disk the results and uploads may use; the oldest are deleted above it (default 2048)",
    )
    parser.add_argument(
        "--keep-days",
        type=float,
        default=30,
        metavar="DAYS",
        help="results and uploads older than this are deleted; 0 keeps them (default 30)",
    )
    parser.set_defaults(handler=run)


def check_address(host: str, port: int) -> None:
    """Refuse a --host and --port that cannot be listened on (a name that does not resolve, a port in use or
    not allowed), before the model loads; uvicorn would only say so in a few lines and exit 3."""
    import socket

    from keytween.errors import InputError

    if not host.strip():
        raise InputError("--host is empty; give an address to listen on, e.g. 127.0.0.1 (0.0.0.0: every one)")
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        with socket.create_server((host, port), family=family):  # SO_REUSEADDR, as uvicorn sets it
            pass
    except (OSError, UnicodeError) as error:
        reason = getattr(error, "strerror", None) or str(error)
        raise InputError(f"cannot listen on --host {host[:100]!r} --port {port}: {reason}") from None


def run(args: argparse.Namespace) -> int:
    """Load nothing yet, serve the app until interrupted (the model loads on first use)."""
    import uvicorn

    from keytween.commands.generate import load_generator
    from keytween.errors import InputError
    from keytween.limits import check_device, check_float, check_int
    from keytween.outputs import check_writable_folder
    from keytween.studio.app import StudioLimits, create_app

    check_int(args.port, "--port", 1, 65535)
    check_int(args.queue, "--queue", 1, 1000)
    quota = check_float(args.quota_mb, "--quota-mb", 0, 1e9, low_open=True)  # 1 PB; 1e308 MB is no int64
    keep_days = check_float(args.keep_days, "--keep-days", 0)
    check_device(args.device)
    check_writable_folder(args.results, "--results")
    check_address(args.host, args.port)
    from keytween.checkpoint import check_model
    from keytween.pipeline import default_model_path

    if args.model is not None or (default_model_path() / "config.json").is_file():
        check_model(default_model_path() if args.model is None else args.model)  # a broken model refused now
    limits = StudioLimits(max_queue=args.queue, max_disk_bytes=int(quota * 1024 * 1024), max_age_days=keep_days)
    try:
        app = create_app(
            lambda: load_generator(args), args.results, limits, host=args.host, allow_hosts=tuple(args.allow_host)
        )
    except OSError as error:
        raise InputError(f"--results {args.results}: {error.strerror}") from None
    print(
        f"keytween studio on http://{args.host}:{args.port}/ (results in {args.results}); Ctrl-C stops it", flush=True
    )
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0
