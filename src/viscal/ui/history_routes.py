"""The web UI's ``/history`` page and its read-only API over the calibration history
(docs/history.md): the same list, parameter plots and diff as ``viscal history``.

* ``GET /api/history/robots``                   robot ids
* ``GET /api/history/list?robot=ID``            calibrations (as ``history list --json``)
* ``GET /api/history/series?robot=ID``          parameters over time (as ``plot --json``)
* ``GET /api/history/plot.png?robot=ID&params=GLOBS``  the plot
* ``GET /api/history/diff?a=A&b=B``             the comparison (as ``diff --json``)

The store is opened per request (read-only use; nothing is created: a missing store is
a 400 with the message).
"""

from __future__ import annotations

import re

from starlette.concurrency import run_in_threadpool
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

from viscal.errors import ViscalError

ID = re.compile(r"[0-9]{1,12}")


def routes(db: str | None, page) -> list[Route]:
    """The routes; ``page``: the handler that serves ``/history`` (the server's pages)."""
    from viscal.history.recorder import finite as _finite

    def store():
        from viscal.history.store import open_store
        return open_store(db, create=False)

    def answer(fn):
        async def handler(request):
            try:
                out = await run_in_threadpool(fn, request.query_params)
            except ViscalError as exc:
                return JSONResponse({"error": str(exc)}, status_code=400)
            return out if isinstance(out, Response) else JSONResponse(_finite(out))
        return handler

    def _robot(st, q):
        from viscal.history.cli import _only_robot
        return _only_robot(st, q.get("robot") or None)

    def robots(q):
        from viscal.history.query import robot_names
        with store() as st, st.read() as conn:
            return {"robots": robot_names(conn)}

    def listing(q):
        from viscal.history.query import list_calibrations
        with store() as st:
            return [c.summary() for c in list_calibrations(st, _robot(st, q))]

    def series(q):
        from viscal.history.query import series as ser
        with store() as st:
            robot = _robot(st, q)
            return {"robot": robot, "units": "SI (m, rad)", "series": ser(st, robot)}

    def plot(q):
        from fnmatch import fnmatch

        from viscal.history.plot import plot_series
        from viscal.history.query import series as ser
        with store() as st:
            robot = _robot(st, q)
            data = ser(st, robot)
        pats = [p for p in (q.get("params") or "").split(",") if p.strip()]
        if pats:
            data = {n: d for n, d in data.items() if any(fnmatch(n, p.strip()) for p in pats)}
        if not data:
            raise ViscalError("no parameter to plot")
        return Response(plot_series(robot, data), media_type="image/png",
                        headers={"Cache-Control": "no-store"})

    def diff(q):
        from viscal.history.compare import diff as cmp
        from viscal.history.query import get
        a, b = q.get("a", ""), q.get("b", "")
        if not (ID.fullmatch(a) and ID.fullmatch(b)):
            raise ViscalError("a and b must be calibration ids")
        with store() as st:
            ca, cb = get(st, int(a)), get(st, int(b))
        return cmp(ca, cb)

    return [Route("/history", page),
            Route("/api/history/robots", answer(robots)),
            Route("/api/history/list", answer(listing)),
            Route("/api/history/series", answer(series)),
            Route("/api/history/plot.png", answer(plot)),
            Route("/api/history/diff", answer(diff))]
