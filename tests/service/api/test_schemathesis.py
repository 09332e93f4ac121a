"""Schemathesis against the service's own OpenAPI, every check it has, over every operation,
with each role's token (bounded: a few examples per operation, no deadline): no 5xx, every
answer as documented (status, media type, body schema), bad input refused, valid input taken.
A real uvicorn server on the digital twin: the robot moves, trials record."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import CHECKS, load_all_checks

from lumenforce.core.limits import TARE_S
from lumenforce.service.app import create_app
from lumenforce.service.auth import Role

from .conftest import make_runtime, served

load_all_checks()
ALL_CHECKS = [CHECKS.get_one(name) for name in CHECKS.get_all_names()]
# the app's OpenAPI document, built without starting anything (for the test ids)
SPEC = create_app(make_runtime(Path(tempfile.gettempdir()) / "lumenforce-spec"),
                  frontend_dir=None).openapi()
OPERATIONS = sorted((method.upper(), path) for path, ops in SPEC["paths"].items()
                    for method in ops)
EXAMPLES = int(os.environ.get("LUMENFORCE_FUZZ_EXAMPLES", "10"))  # more: a deeper run


# a tare (POST /api/ft/tare, and a trial's start with tare_on_start) averages the sensor for
# [ft_sensor] tare_s when the request names no duration: the fuzzed service's default is short
FUZZ_RIG_TARE_S = 0.2


@pytest.fixture(scope="module")
def live_service(tmp_path_factory) -> Iterator[tuple[str, dict[Role, str]]]:
    runtime = make_runtime(tmp_path_factory.mktemp("fuzz"),
                           ft_sensor={"tare_s": FUZZ_RIG_TARE_S})
    with served(runtime) as url:
        yield url, {role: runtime.tokens.token(role) for role in Role}


def test_every_operation_is_fuzzed():
    assert len(OPERATIONS) >= 27


# where valid-by-schema is not valid-by-content, the one check that assumes it is off: an EI
# table upload is a text body ("a string" is all a schema can say; sorted unique distances
# and EI within bounds are the reader's to check, a 400 naming the line), and a homography
# must be invertible with a physical scale (a 422 saying so), which no JSON Schema can state;
# nor that an image shows a checkerboard or has the camera's size, or that a calibration
# file's matrices are a calibration (the readers' 400 / 422 name the cause)
NOT_BY_SCHEMA = {("PUT", "/api/config/guidewire"): {"positive_data_acceptance"},
                 ("PUT", "/api/config/calibration"): {"positive_data_acceptance"},
                 ("PUT", "/api/config/calibration/file"): {"positive_data_acceptance"},
                 ("POST", "/api/config/calibration/checkerboard"): {"positive_data_acceptance"},
                 ("PUT", "/api/config/roadmap"): {"positive_data_acceptance"}}


# a tare answers once it has averaged the sensor for duration_s (up to TARE_S.hi = 10 s): the
# fuzzed durations within the allowed range are scaled into [TARE_S.lo, FUZZ_TARE_S] (still
# valid, still distinct, the lowest bound kept; out-of-range ones are left for the refusal)
FUZZ_TARE_S = 0.5
TARE = ("POST", "/api/ft/tare")


def _short_tare(case):
    body = case.body
    if isinstance(body, dict):
        duration = body.get("duration_s")
        if (isinstance(duration, int | float) and not isinstance(duration, bool)
                and TARE_S.lo <= duration <= TARE_S.hi):
            scale = (FUZZ_TARE_S - TARE_S.lo) / (TARE_S.hi - TARE_S.lo)
            body["duration_s"] = min(duration, TARE_S.lo + (duration - TARE_S.lo) * scale)
    return case


@pytest.mark.parametrize(("method", "path"), OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_operation_conforms(method, path, live_service):
    base, tokens = live_service
    schema = schemathesis.openapi.from_dict(SPEC)
    operation = schema[path][method]

    strategy = operation.as_strategy()
    if (method, path) == TARE:
        strategy = strategy.map(_short_tare)

    @given(case=strategy)
    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    def run(case) -> None:
        for role in Role:
            case.call_and_validate(base_url=base, checks=checks,
                                   headers={"Authorization": f"Bearer {tokens[role]}"})

    skip = NOT_BY_SCHEMA.get((method, path), set())
    checks = [check for check in ALL_CHECKS if check.__name__ not in skip]

    run()
