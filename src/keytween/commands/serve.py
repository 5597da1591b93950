"""`keytween serve`: keytween studio, a local web app for generating and editing motions."""

from __future__ import annotations

import argparse

from keytween.settings.options import add_option, check_options
from keytween.settings.run import ServeSettings


def register(commands: argparse._SubParsersAction) -> None:
    """Add the serve subcommand."""
    parser = commands.add_parser(
        "serve",
        help="keytween studio: a local web page to generate, view and edit motions",
        description="Serve keytween studio on http://HOST:PORT/: a prompt, keyframes posed joint by joint (IK), "
        "taken from library motions or loaded from JSON, a dope sheet with undo, generation with progress, a 3D "
        "viewer, editing and downloads. The HTTP API is documented at /docs (offline), its spec at /openapi.json.",
    )
    add_option(parser, ServeSettings, "host")
    add_option(parser, ServeSettings, "port")
    parser.add_argument(
        "--model",
        help="model folder, checkpoint or run folder, or a shipped model: default, procedural, vocabulary "
        "(default: default)",
    )
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    add_option(parser, ServeSettings, "results", metavar="DIR")
    add_option(parser, ServeSettings, "queue")
    parser.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a host name the studio also answers to (repeatable), e.g. this machine's name when "
        "--host 0.0.0.0; requests naming any other Host are refused (DNS rebinding)",
    )
    add_option(parser, ServeSettings, "quota_mb")
    add_option(parser, ServeSettings, "keep_days")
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
    """Check the options, listen at once, and build the app and load the model in the background
    (studio.lazy): the port opens before torch is imported; requests made meanwhile wait for it."""
    import uvicorn

    from keytween.errors import InputError
    from keytween.limits import check_device
    from keytween.outputs import check_writable_folder
    from keytween.studio.lazy import LazyApp

    check_options(args, ServeSettings, ("port", "queue", "quota_mb", "keep_days"))
    if args.device != "cpu":  # the CPU is always there; asking torch would import it before listening
        check_device(args.device)
    check_writable_folder(args.results, "--results")
    check_address(args.host, args.port)
    if args.model is not None:  # a model of the user's own: a broken one is refused now (this imports torch)
        from keytween.checkpoint import check_model

        check_model(args.model)

    def build():
        from keytween.commands.sampling_options import load_generator
        from keytween.studio.app import StudioLimits, create_app

        limits = StudioLimits(
            max_queue=args.queue, max_disk_bytes=int(args.quota_mb * 1024 * 1024), max_age_days=args.keep_days
        )
        try:
            return create_app(
                lambda: load_generator(args), args.results, limits, host=args.host, allow_hosts=tuple(args.allow_host)
            )
        except OSError as error:
            raise InputError(f"--results {args.results}: {error.strerror}") from None

    print(
        f"keytween studio on http://{args.host}:{args.port}/ (results in {args.results}); Ctrl-C stops it", flush=True
    )
    uvicorn.run(LazyApp(build, warm=lambda app: app.state.studio.warm()), host=args.host, port=args.port,
                log_level="warning")  # fmt: skip
    return 0
