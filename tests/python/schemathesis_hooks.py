"""Schemathesis hooks for tests/python/schemathesis.sh (SCHEMATHESIS_HOOKS).

HTTP forbids control characters in header values (RFC 9110 section 5.5:
field-value is visible characters, spaces, tabs and obs-text). The server's
HTTP layer (hyper) answers a request carrying one with a bare 400 and closes
the connection before any handler runs, so such a call tests the HTTP parser,
not the API contract; schemathesis' negative mode generates them for header
parameters (e.g. `Idempotency-Key` values violating its pattern). Cases with
one are not sent; every other generated case is.
"""

import schemathesis


def _http_field_value(value):
    return not isinstance(value, str) or not any((ord(c) < 32 and c != "\t") or ord(c) == 127 for c in value)


@schemathesis.hook
def filter_case(context, case):
    return all(_http_field_value(v) for v in (case.headers or {}).values())
