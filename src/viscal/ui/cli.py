"""CLI: ``viscal serve`` — the live, summary and review pages on a local web server."""

from __future__ import annotations

import math

from viscal.errors import ViscalError


def run_serve(args) -> int:
    try:
        import uvicorn  # noqa: F401
        import starlette  # noqa: F401
    except ImportError:
        raise ViscalError("the web pages need the 'ui' extra: pip install 'viscal[ui]'") from None
    from viscal.capture.cli import open_robot
    from viscal.robots import load_model, load_robot
    from viscal.ui.server import Server, check_bind, create_app, http_url, is_loopback
    from viscal.ui.session import Session

    check_bind(args.host, args.token)
    if not 1 <= args.port <= 65535 and args.port != 0:
        raise ViscalError(f"--port must be in 1..65535, got {args.port}")
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise ViscalError(f"--fps must be a positive frame rate (frames/s), got {args.fps}")
    if not 0.1 <= args.live_scale <= 1.0:
        raise ViscalError(f"--live-scale must be in [0.1, 1], got {args.live_scale}")
    driver = open_robot(args.robot, args.sim_seed, args.day)
    # a live backend names its model (ros2: the ROBOT.yaml's robot); the simulator's spec is one
    name = getattr(driver, "model_name", None) or args.robot.partition(":")[2]
    nominal = getattr(driver, "nominal", None)  # a simulator's own model (sim:panda-board)
    previous = load_model(args.initial) if args.initial else (
        nominal if hasattr(nominal, "joint_names") else load_robot(name))
    updated = load_model(args.updated) if args.updated else None
    if hasattr(driver, "board"):  # a board robot: the board pages (viscal.ui.boardsession)
        from viscal.ui.boardsession import BoardSession
        session = BoardSession(driver, previous, data=args.data, updated=updated,
                               history_db=args.db)
    else:
        session = Session(driver, previous, data=args.data, updated=updated, configs=args.configs,
                          live_scale=args.live_scale, target=args.target)
    if args.teleop and hasattr(driver, "start_teleop"):
        import numpy as np

        from viscal.sim.truth import sample_configurations
        rng = np.random.default_rng(args.sim_seed + 1000)
        driver.start_teleop(sample_configurations(previous, 200, rng), speed=0.3, dwell=2.0)
    app = create_app(session, token=args.token, loopback_only=is_loopback(args.host),
                     max_fps=args.fps, history_db=args.db)
    try:
        server = Server(app, args.host, args.port)
    except ViscalError:
        session.close()
        raise
    url = http_url(args.host, server.port, "/live")
    if args.token:
        url += f"?token={args.token}"
    try:
        with server:  # the address is printed once the server accepts connections
            print(f"viscal serve: {url}  (pages /live /summary /review; Ctrl-C stops)",
                  flush=True)
            while server._thread.is_alive():
                server._thread.join(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return 0


def register(sub) -> None:
    p = sub.add_parser("serve", help="the live, summary and review pages (local web server)",
                       description="Serve the GenVisCalData (live), SumVisCal (summary) and "
                                   "RoboVisCal (review) pages. Binds 127.0.0.1 unless --host; "
                                   "any other address needs --token.")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    from viscal.history.recorder import add_db_option
    add_db_option(p)  # the /history page's store
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 = any free)")
    p.add_argument("--token", help="secret every state-changing request must carry "
                                   "(required for a non-loopback --host)")
    p.add_argument("--robot", default="sim:robonaut-a", help="robot backend (default "
                   "sim:robonaut-a; sim:panda-board for the board hand-eye pages)")
    p.add_argument("--data", help="calibration set (CSV) to summarise, review and log into")
    p.add_argument("--configs", help="configurations for an active collection (default: the "
                                     "shipped 65-configuration set)")
    p.add_argument("--initial", help="previous calibration (model file; default the nominal model)")
    p.add_argument("--updated", help="updated calibration (model file; default: the previous "
                                     "until a calibration runs from the page)")
    p.add_argument("--sim-seed", type=int, default=0, help="simulator: the as-built robot")
    p.add_argument("--day", type=int, default=0, help="simulator: the power cycle")
    p.add_argument("--teleop", action="store_true",
                   help="simulator: someone else moves the robot (for the live page)")
    p.add_argument("--fps", type=float, default=20.0,
                   help="live view frame-rate cap, frames/s (> 0, default 20)")
    p.add_argument("--live-scale", type=float, default=0.375,
                   help="live view render resolution, fraction of the camera's (default 0.375)")
    p.add_argument("--target", help="several arms: the fixture the live view measures and logs "
                                    "(default the primary; the live page can switch)")
    p.set_defaults(func=run_serve)
