"""``/docs`` (Swagger UI) and ``/redoc`` (ReDoc) from the files vendored in
``web/vendor/`` (``web/vendor/README.md``: versions, licences): the pages work on a
tower network without internet (FastAPI's own load them from a CDN, ReDoc's also web
fonts)."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse

# ReDoc draws its maker's logo from cdn.redoc.ly (and hides it when that fails): images
# from this server only, so that the pages ask no other host for anything
POLICY = {"Content-Security-Policy": "img-src 'self' data:"}


def install_docs(app: FastAPI, static: str) -> None:
    """The two pages on ``app`` (made with ``docs_url=None, redoc_url=None``), their
    scripts from the web folder mounted at the URL path ``static``."""
    title = f"{app.title}: API"
    favicon, vendor = f"{static}/favicon.svg", f"{static}/vendor"

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui() -> HTMLResponse:
        # no validator badge: it would ask validator.swagger.io about the schema
        page = get_swagger_ui_html(
            openapi_url=app.openapi_url, title=title,
            swagger_js_url=f"{vendor}/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url=f"{vendor}/swagger-ui/swagger-ui.css",
            swagger_favicon_url=favicon, swagger_ui_parameters={"validatorUrl": None})
        page.headers.update(POLICY)
        return page

    @app.get("/redoc", include_in_schema=False)
    async def redoc() -> HTMLResponse:
        page = get_redoc_html(openapi_url=app.openapi_url, title=title,
                              redoc_js_url=f"{vendor}/redoc/redoc.standalone.js",
                              redoc_favicon_url=favicon, with_google_fonts=False)
        page.headers.update(POLICY)
        return page
