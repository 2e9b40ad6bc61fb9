"""Validates FHIR R4 bundles with an independent validator: fhir.resources
6.1.0 (FHIR 4.0.1 models on pydantic 1; tests/python/ensure_fhir_venv.sh).

fhir.resources checks structure, cardinality, primitive formats (dates,
instants, ids, uris) and rejects unknown fields, but not the required value
sets of coded elements, nor the bundle's invariants. Those that podokin's
bundles use are checked here from the FHIR R4 specification:
  - Bundle.type (bundle-type), Observation.status (observation-status),
    DiagnosticReport.status (diagnostic-report-status), Identifier.use
    (identifier-use), required bindings;
  - bdl-7: fullUrl unique in the bundle; every `reference` resolves to an
    entry's fullUrl (a collection bundle here is self-contained);
  - obs-7: a component's code differs from the Observation's code;
  - Quantity: a UCUM system carries a code;
  - privacy (podokin's rule, not FHIR's): the Patient has no name, birth
    date, telecom or address.
The validator first proves it rejects: one bundle with an unknown field and
one with an invalid status must fail, or the run fails.

Usage: validate_fhir.py BUNDLE.json...   Prints one JSON line per file and
exits non-zero on the first invalid bundle.
"""

import copy
import json
import sys

from fhir.resources.bundle import Bundle
from fhir.resources import get_fhir_model_class

assert __import__("fhir.resources").resources.__fhir_version__ == "4.0.1"

BUNDLE_TYPES = {"document", "message", "transaction", "transaction-response", "batch",
                "batch-response", "history", "searchset", "collection"}
OBSERVATION_STATUS = {"registered", "preliminary", "final", "amended", "corrected",
                      "cancelled", "entered-in-error", "unknown"}
REPORT_STATUS = {"registered", "partial", "preliminary", "final", "amended", "corrected",
                 "appended", "cancelled", "entered-in-error", "unknown"}
IDENTIFIER_USE = {"usual", "official", "temp", "secondary", "old"}
UCUM = "http://unitsofmeasure.org"


def walk(node, path=""):
    """Yields (path, dict) for every object in a JSON tree."""
    if isinstance(node, dict):
        yield path, node
        for k, v in node.items():
            yield from walk(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from walk(v, f"{path}[{i}]")


def check(bundle):
    """Raises ValueError (or pydantic's error) for an invalid bundle; returns counts."""
    Bundle.parse_obj(bundle)
    if bundle.get("type") not in BUNDLE_TYPES:
        raise ValueError(f"Bundle.type {bundle.get('type')!r}")
    urls = [e.get("fullUrl") for e in bundle.get("entry", [])]
    if len(set(urls)) != len(urls) or None in urls:
        raise ValueError("bdl-7: fullUrl missing or not unique")
    counts = {}
    for i, entry in enumerate(bundle.get("entry", [])):
        res = entry["resource"]
        rt = res["resourceType"]
        counts[rt] = counts.get(rt, 0) + 1
        get_fhir_model_class(rt).parse_obj(res)
        where = f"entry[{i}] {rt}"
        if rt == "Observation":
            if res.get("status") not in OBSERVATION_STATUS:
                raise ValueError(f"{where}: status {res.get('status')!r}")
            for c in res.get("component", []):
                if c.get("code") == res.get("code"):
                    raise ValueError(f"{where}: obs-7 component code equals the code")
        if rt == "DiagnosticReport" and res.get("status") not in REPORT_STATUS:
            raise ValueError(f"{where}: status {res.get('status')!r}")
        if rt == "Patient":
            for absent in ("name", "birthDate", "telecom", "address"):
                if absent in res:
                    raise ValueError(f"{where}: carries {absent}")
        for path, obj in walk(res):
            if "reference" in obj and obj["reference"] not in urls:
                raise ValueError(f"{where}{path}: reference {obj['reference']} not in the bundle")
            if "use" in obj and path.endswith("]") and ".identifier" in path and obj["use"] not in IDENTIFIER_USE:
                raise ValueError(f"{where}{path}: identifier use {obj['use']!r}")
            if obj.get("system") == UCUM and "value" in obj and not obj.get("code"):
                raise ValueError(f"{where}{path}: UCUM quantity without a code")
    return counts


def must_reject(bundle, what):
    try:
        check(bundle)
    except Exception:
        return
    raise SystemExit(f"validate_fhir: the validator accepted {what}; it cannot be trusted")


def self_check(sample):
    """The validator rejects what it must, on a copy of a real bundle."""
    obs = [e for e in sample["entry"] if e["resource"]["resourceType"] == "Observation"]
    if not obs:
        return False
    bad = copy.deepcopy(sample)
    next(e for e in bad["entry"] if e["resource"]["resourceType"] == "Observation")["resource"]["valueFoo"] = 1
    must_reject(bad, "an unknown field")
    bad = copy.deepcopy(sample)
    next(e for e in bad["entry"] if e["resource"]["resourceType"] == "Observation")["resource"]["status"] = "done"
    must_reject(bad, "an invalid Observation.status")
    bad = copy.deepcopy(sample)
    bad["entry"][0]["resource"]["birthDate"] = "1950-01-01"
    must_reject(bad, "a Patient birth date")
    return True


def main(paths):
    checked = False
    for p in paths:
        with open(p, encoding="utf-8") as f:
            bundle = json.load(f)
        if not checked:
            checked = self_check(bundle)
        try:
            counts = check(bundle)
        except Exception as e:
            print(json.dumps({"file": p, "valid": False, "error": str(e)[:2000]}))
            return 1
        print(json.dumps({"file": p, "valid": True, "resources": counts}))
    if not checked:
        print("validate_fhir: no bundle held an Observation to run the self-check on", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
