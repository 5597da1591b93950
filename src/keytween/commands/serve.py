"""`keytween serve`: keytween studio, a local web app for generating and editing motions."""

from __future__ import annotations

import argparse


def register(commands: argparse._SubParsersAction) -> None:
    """Add the serve subcommand."""
    parser = commands.add_parser(
        "serve", help="keytween studio: a local web page to generate, view and edit motions",
        description="Serve keytween studio on http://HOST:PORT/: a prompt, keyframes picked from library motions "
        "or dragged on the ground, generation with progress, a 3D viewer, editing and downloads. The HTTP API's "
        "OpenAPI spec is at /openapi.json.",
    )  # fmt: skip
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine)")
    parser.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    parser.add_argument("--model", help="model folder, checkpoint or run folder, or a shipped model: default, "
                        "procedural (default: default)")
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    parser.add_argument("--results", default="studio-results", metavar="DIR",
                        help="folder for results and uploads (default ./studio-results)")  # fmt: skip
    parser.add_argument("--queue", type=int, default=8, help="most jobs that may wait (default 8)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Load nothing yet, serve the app until interrupted (the model loads on first use)."""
    import uvicorn

    from keytween.commands.generate import load_generator
    from keytween.errors import InputError
    from keytween.studio.app import StudioLimits, create_app

    if not 1 <= args.port <= 65535:
        raise InputError(f"--port must be in 1..65535, got {args.port}")
    if args.queue < 1:
        raise InputError(f"--queue must be at least 1, got {args.queue}")
    app = create_app(lambda: load_generator(args), args.results, StudioLimits(max_queue=args.queue))
    print(f"keytween studio on http://{args.host}:{args.port}/ (results in {args.results}); Ctrl-C stops it",
          flush=True)  # fmt: skip
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0
