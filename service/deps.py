"""Request dependencies: settings, API keys, content types."""

from __future__ import annotations

import email.message
import hmac
from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader

from service.problems import UnauthorizedError, UnsupportedMediaTypeError
from service.settings import Settings

api_key_header = APIKeyHeader(
    name="X-API-Key",
    auto_error=False,
    description="Required on /v1/* only when the service has API keys (VECOMP_API_KEYS).",
)


def app_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


SettingsDep = Annotated[Settings, Depends(app_settings)]


def require_api_key(
    settings: SettingsDep, key: Annotated[str | None, Security(api_key_header)] = None
) -> None:
    """401 unless API keys are off or the request's `X-API-Key` is one of them."""
    if not settings.api_keys:
        return
    if key is None:
        raise UnauthorizedError("this service requires an API key in the X-API-Key header")
    if not any(hmac.compare_digest(key.encode(), k.encode()) for k in settings.api_keys):
        raise UnauthorizedError("the X-API-Key header does not hold a valid API key")


def media_type(request: Request) -> str | None:
    """The request's media type (lower case, no parameters), None without a Content-Type."""
    value = request.headers.get("content-type")
    if not value:
        return None
    message = email.message.Message()
    message["content-type"] = value
    return message.get_content_type().lower()


def is_json(media: str | None) -> bool:
    return media is not None and (media == "application/json" or media.endswith("+json"))


async def require_json(request: Request) -> None:
    """415 for a non-empty body that is not JSON."""
    media = media_type(request)
    if is_json(media):
        return
    if media is None and not await request.body():
        return  # no body at all: request validation answers 422
    raise UnsupportedMediaTypeError(
        f"this operation accepts application/json, not {media or 'a body without Content-Type'}"
    )
