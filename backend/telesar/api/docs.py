"""/docs served offline: Swagger UI's assets from the `swagger-ui-bundle` package under
/docs/assets/, so the API page needs no internet (FastAPI's default loads them from a CDN).
ReDoc has no offline bundle here, so /redoc is not offered.

The bundled Swagger UI (4.15) refuses `openapi: 3.1.x`, which FastAPI emits; the page reads
/docs/openapi.json, the same document labelled 3.0.3 (what it uses of 3.1 — `null` in
`anyOf` types — it shows as is). /openapi.json itself stays the true 3.1 document."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS = "/docs/assets"


def install(app: FastAPI) -> None:
    """Serve /docs with local assets (create the app with docs_url=None, redoc_url=None)."""
    import swagger_ui_bundle

    app.mount(ASSETS, StaticFiles(directory=str(swagger_ui_bundle.swagger_ui_path)), name="swagger-ui")

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url="/docs/openapi.json",
            title=f"{app.title} — API",
            swagger_js_url=f"{ASSETS}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS}/swagger-ui.css",
            swagger_favicon_url=f"{ASSETS}/favicon-32x32.png",
            oauth2_redirect_url="/docs/oauth2-redirect",
        )

    @app.get("/docs/openapi.json", include_in_schema=False)
    async def openapi_for_swagger_ui() -> dict[str, Any]:
        return {**app.openapi(), "openapi": "3.0.3"}

    @app.get("/docs/oauth2-redirect", include_in_schema=False)
    async def oauth2_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()
