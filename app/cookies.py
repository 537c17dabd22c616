"""The server's cookies, named and set in one place: every one is HttpOnly, and Secure
whenever the server is configured so (`LEGIBLE_COOKIES_SECURE`, behind an HTTPS proxy) or
the request came over HTTPS."""

from __future__ import annotations

from typing import Literal

from fastapi import Request, Response

from contracts.languages import SOURCE_LANGUAGE

#: The dashboard's session, and the login form's double-submit token.
ADMIN_COOKIE = "legible_admin"
LOGIN_COOKIE = "legible_login_csrf"
#: A browser that has logged in to an account before (accounts.device_token): it is spared
#: the account-wide login throttle. Kept for a year.
DEVICE_COOKIE = "legible_admin_device"
DEVICE_COOKIE_S = 365 * 24 * 3600
#: The language of the study a participant was last in, for the pages of no study's route
#: (the server's error pages); outside the "legible_" names, which mean "has a session".
LANGUAGE_COOKIE = "study_language"
#: How long a participant's session cookie lasts: a session can be resumed for two weeks.
PARTICIPANT_COOKIE_S = 14 * 24 * 3600


#: Every participant cookie's name begins so (then the study's name); the dashboard's
#: cookies too, so readers that want a participant's check the value.
PARTICIPANT_PREFIX = "legible_"


def participant_cookie(study_name: str) -> str:
    """The cookie that holds a participant's session token in one study."""
    return f"{PARTICIPANT_PREFIX}{study_name}"


def set_cookie(request: Request, response: Response, name: str, value: str, *,
               samesite: Literal["lax", "strict"], max_age: int, path: str = "/") -> None:
    secure = request.app.state.settings.cookies_secure or request.url.scheme == "https"
    response.set_cookie(name, value, httponly=True, samesite=samesite, secure=secure,
                        path=path, max_age=max_age)


def set_participant_cookie(request: Request, response: Response, study_name: str,
                           token: str) -> None:
    """The participant's session (SameSite=Lax: a recruitment platform's link opens the
    study from another site)."""
    set_cookie(request, response, participant_cookie(study_name), token, samesite="lax",
               max_age=PARTICIPANT_COOKIE_S)


def set_language_cookie(request: Request, response: Response, language: str) -> None:
    """The participant pages' language (app/i18n.py), set by every participant page of a
    study in another language than the source's; a page of a source-language study takes
    away the cookie an earlier study left (so no cookie at all where every study is in
    the source language)."""
    held = request.cookies.get(LANGUAGE_COOKIE)
    if language == SOURCE_LANGUAGE:
        if held is not None:
            response.delete_cookie(LANGUAGE_COOKIE, path="/")
    elif held != language:
        set_cookie(request, response, LANGUAGE_COOKIE, language, samesite="lax",
                   max_age=PARTICIPANT_COOKIE_S)
