"""The board pages' own read-only API (the rest is the server's, answered by
:class:`viscal.ui.boardsession.BoardSession`):

* ``GET /api/set/{i}/thumb.jpg``   a sample's thumbnail with its detected corners
* ``GET /api/coverage``            the rotation spread (rad) and the mounts' predicted sigma (m, rad)
* ``GET /api/calibration``         the last calibration from the page: the TF and the texts to copy
"""

from __future__ import annotations

from starlette.concurrency import run_in_threadpool
from starlette.responses import Response
from starlette.routing import Route


def routes(session, get, index) -> list[Route]:
    """Routes for a board session (none for any other); ``get`` the server's GET wrapper,
    ``index`` its sample-index parser."""
    if not hasattr(session, "thumbnail"):
        return []

    @get
    async def thumb(request):
        jpeg = await run_in_threadpool(session.thumbnail, index(request))
        return Response(jpeg, media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    @get
    async def coverage(request):
        return await run_in_threadpool(session.coverage)

    @get
    async def calibration(request):
        return {"calibration": session.result_info()}

    return [Route("/api/set/{i}/thumb.jpg", thumb), Route("/api/coverage", coverage),
            Route("/api/calibration", calibration)]
