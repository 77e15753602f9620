"""The pages a person looks at: the playground at ``/`` and the API docs at ``/docs``, ``/redoc``.

Everything is served from ``service/static`` (plain HTML/CSS/JS, no build step); Swagger UI and
ReDoc are vendored, pinned npm files (``service/static/vendor/README.md``), so the pages render
with no network access. None of these routes is part of the API schema.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from starlette.responses import FileResponse, HTMLResponse, RedirectResponse
from starlette.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
STATIC_URL = "/static"
VENDOR = f"{STATIC_URL}/vendor"
OPENAPI_URL = "/openapi.json"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"
TITLE = "Path planner"

router = APIRouter(include_in_schema=False)

# validatorUrl none: Swagger UI would otherwise ask validator.swagger.io to check the schema.
SWAGGER_PARAMETERS = {
    "validatorUrl": None,
    "displayOperationId": True,
    "defaultModelsExpandDepth": 0,
    "tryItOutEnabled": True,
}


def static_files() -> StaticFiles:
    """The ``/static`` mount (playground, vendored docs assets)."""
    return StaticFiles(directory=STATIC_DIR)


@router.get("/")
async def playground() -> FileResponse:
    """The playground: pick or draw a map, run planners side by side, compare."""
    return FileResponse(STATIC_DIR / "index.html", media_type="text/html")


@router.get("/ui")
async def playground_alias() -> RedirectResponse:
    """``/ui`` is where some look for it: the playground is at ``/``."""
    return RedirectResponse("/", status_code=308)


@router.get("/docs")
async def swagger_ui() -> HTMLResponse:
    return get_swagger_ui_html(
        openapi_url=OPENAPI_URL,
        title=f"{TITLE} – Swagger UI",
        swagger_js_url=f"{VENDOR}/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url=f"{VENDOR}/swagger-ui/swagger-ui.css",
        swagger_favicon_url=f"{VENDOR}/swagger-ui/favicon-32x32.png",
        oauth2_redirect_url=OAUTH2_REDIRECT_URL,
        swagger_ui_parameters=SWAGGER_PARAMETERS,
    )


@router.get(OAUTH2_REDIRECT_URL)
async def swagger_ui_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/redoc")
async def redoc() -> HTMLResponse:
    return get_redoc_html(
        openapi_url=OPENAPI_URL,
        title=f"{TITLE} – ReDoc",
        redoc_js_url=f"{VENDOR}/redoc/redoc.standalone.js",
        redoc_favicon_url=f"{VENDOR}/swagger-ui/favicon-32x32.png",
        with_google_fonts=False,
    )
