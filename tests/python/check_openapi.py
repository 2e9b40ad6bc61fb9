"""Checks the served OpenAPI document: equal to the committed one and valid
OpenAPI 3.1 for openapi-spec-validator. Usage: check_openapi.py SERVED COMMITTED"""

import json
import sys

from openapi_spec_validator import OpenAPIV31SpecValidator

served = json.load(open(sys.argv[1]))
committed = json.load(open(sys.argv[2]))
ok = True
if served != committed:
    print("check_openapi: the served /openapi.json differs from openapi/openapi.json "
          "(regenerate: cargo run -- openapi > openapi/openapi.json)")
    ok = False
errors = list(OpenAPIV31SpecValidator(served).iter_errors())
for e in errors[:20]:
    print(f"check_openapi: {'/'.join(str(p) for p in e.absolute_path)}: {e.message[:300]}")
print(f"check_openapi: openapi-spec-validator (OpenAPI {served.get('openapi')}): {len(errors)} errors")
sys.exit(0 if ok and not errors else 1)
