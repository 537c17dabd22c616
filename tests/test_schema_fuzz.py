"""Schemathesis against the app's OpenAPI schema: generated input never gets a 5xx.

Every operation of the schema is fuzzed with the cookie of a real participant (so requests
reach the handlers behind the ownership checks, not only the 403s).
"""

from __future__ import annotations

import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given
from hypothesis import settings as hyp_settings

from app.main import create_app


def test_no_server_errors_on_generated_input(settings, study_id):
    app = create_app(settings)
    client = TestClient(app)
    client.post("/s/t1/consent", data={"decision": "agree"})
    cookies = dict(client.cookies)
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 8
    failures = []
    for operation in operations:
        @given(case=operation.as_strategy())
        @hyp_settings(max_examples=20, deadline=None, database=None,
                      suppress_health_check=list(HealthCheck))
        def fuzz(case):
            response = case.call(cookies=cookies)
            if response.status_code >= 500:
                failures.append((case.method, case.formatted_path, response.status_code,
                                 response.text[:200]))

        fuzz()
    assert failures == []
