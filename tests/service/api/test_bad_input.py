"""Bad input is a 4xx naming the problem, never a 5xx: malformed JSON, wrong types, unknown
ids, out-of-range jog, oversized uploads, a bad EI CSV, bad configuration values."""

import pytest

from lumenforce.core.profiles import get_profile
from lumenforce.service.auth import Role

from .conftest import MAX_UPLOAD_BYTES

OP = Role.operator
CREATE = {"target": "LSA", "guidewire": "stiff-035", "operator": "ab"}


def _post_raw(service, path, content, method="POST", content_type="application/json"):
    return service.client.request(method, path, content=content,
                                  headers={**service.auth(OP), "Content-Type": content_type})


@pytest.mark.parametrize(("path", "method"), [
    ("/api/trials", "POST"), ("/api/robot/jog", "POST"), ("/api/config/calibration", "PUT"),
    ("/api/config/segmentation", "PUT"), ("/api/config/safety", "PUT"),
    ("/api/config/guidewire", "PUT")])
@pytest.mark.parametrize("content", [b'{"target": ', b"not json", b"[1, 2", b'{"a": 1,}'])
def test_malformed_json_is_400(service, path, method, content):
    response = _post_raw(service, path, content, method)
    assert response.status_code == 400, response.text
    assert "malformed JSON" in response.json()["detail"]


@pytest.mark.parametrize(("body", "field"), [
    ({**CREATE, "target": "XYZ"}, "target"), ({**CREATE, "guidewire": 5}, "guidewire"),
    ({**CREATE, "operator": ""}, "operator"), ({"target": "RCCA"}, "guidewire"),
    ({**CREATE, "extra": 1}, "extra"), ([1, 2], "body"), ("RCCA", "body")])
def test_bad_trial_is_422_naming_the_field(service, body, field):
    response = service.client.post("/api/trials", json=body, headers=service.auth(OP))
    assert response.status_code == 422, response.text
    assert field in response.json()["detail"]


@pytest.mark.parametrize("path", ["/api/trials/{}", "/api/trials/{}/summary",
                                  "/api/trials/{}/frames.csv"])
def test_unknown_trial_is_404_naming_it(service, path):
    response = service.client.get(path.format(424242), headers=service.auth(Role.researcher))
    assert response.status_code == 404
    assert "424242" in response.json()["detail"]


@pytest.mark.parametrize("trial_id", ["abc", "0", "-3", "1.5", str(2**70)])
def test_bad_trial_id_is_422(service, trial_id):
    response = service.client.get(f"/api/trials/{trial_id}", headers=service.auth(OP))
    assert response.status_code == 422, response.text
    assert "trial_id" in response.json()["detail"]


@pytest.mark.parametrize(("content", "field", "code"), [
    (b'{"insertion_mm_s": 25.0, "rotation_deg_s": 0}', "insertion_mm_s", 422),
    (b'{"insertion_mm_s": -20.01, "rotation_deg_s": 0}', "insertion_mm_s", 422),
    (b'{"insertion_mm_s": 0, "rotation_deg_s": 1000}', "rotation_deg_s", 422),
    (b'{"insertion_mm_s": NaN, "rotation_deg_s": 0}', "insertion_mm_s", 422),
    (b'{"insertion_mm_s": Infinity}', "insertion_mm_s", 422),
    (b'{"insertion_mm_s": "fast"}', "insertion_mm_s", 422),
    (b'{"insertion_mm_s": 1, "speed": 2}', "speed", 422),
    (b'{}', "insertion_mm_s", 422)])
def test_bad_jog_is_refused(service, content, field, code):
    response = _post_raw(service, "/api/robot/jog", content)
    assert response.status_code == code, response.text
    assert field in response.json()["detail"]
    state = service.client.get("/api/robot", headers=service.auth(OP)).json()
    assert state["jog_active"] is False


def test_out_of_range_jog_names_the_limit(service):
    response = service.client.post("/api/robot/jog", json={"insertion_mm_s": 25.0},
                                   headers=service.auth(OP))
    limit = service.runtime.robot.limits.max_insertion_mm_s
    assert response.status_code == 422
    assert f"{limit:g} mm/s" in response.json()["detail"]


def _csv(rows):
    return ("distance_from_tip_mm,ei_Nmm2\n" + "".join(f"{d},{e}\n" for d, e in rows)).encode()


@pytest.mark.parametrize(("content", "words"), [
    (_csv([(0, 5.0), (10, -1.0)]), [":3:", "ei_Nmm2", "> 0"]),
    (_csv([(0, 5.0), (0, 7.0)]), [":3:", "duplicate distance"]),
    (b"distance_from_tip_mm,stiffness\n0,1\n", ["missing column", "ei_Nmm2"]),
    (b"distance_from_tip_mm,ei_Nmm2\n0,abc\n", [":2:", "not a number"]),
    (b"distance_from_tip_mm,ei_Nmm2\n", ["no data rows"]),
    (b"\xff\xfe\x00binary", ["UTF-8"]),
    (b"   ", ["empty upload"])])
def test_bad_ei_csv_is_400_naming_the_row(service, content, words):
    before = service.client.get("/api/config/guidewire", headers=service.auth(OP)).json()
    response = _post_raw(service, "/api/config/guidewire", content, "PUT", "text/csv")
    assert response.status_code == 400, response.text
    for word in words:
        assert word in response.json()["detail"]
    after = service.client.get("/api/config/guidewire", headers=service.auth(OP)).json()
    assert after == before  # the profile in use did not change


def test_good_ei_csv_is_used(service):
    table = get_profile("stiff-035").case_fields()["ei_profile"]
    response = service.client.put(
        "/api/config/guidewire?diameter_mm=0.6&name=my%20wire", content=_csv(table),
        headers={**service.auth(OP), "Content-Type": "text/csv"})
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["csv"] is True and body["diameter_mm"] == 0.6
    assert body["profile"].startswith("my-wire-") and body["source"] == "api"
    assert body["ei_profile"] == [[float(d), float(e)] for d, e in sorted(table)]
    back = service.client.put("/api/config/guidewire", json={"profile": "stiff-035"},
                              headers=service.auth(OP))
    assert back.status_code == 200 and back.json()["csv"] is False


def test_oversized_upload_is_413(service):
    big = _csv([(i, 1.0 + i) for i in range(MAX_UPLOAD_BYTES // 8)])
    assert len(big) > MAX_UPLOAD_BYTES
    response = _post_raw(service, "/api/config/guidewire", big, "PUT", "text/csv")
    assert response.status_code == 413
    assert str(MAX_UPLOAD_BYTES) in response.json()["detail"]

    def chunks():  # no Content-Length: counted while streaming
        for _ in range(5):
            yield big[: MAX_UPLOAD_BYTES // 2]
    response = service.client.put("/api/config/guidewire", content=chunks(),
                                  headers={**service.auth(OP), "Content-Type": "text/csv"})
    assert response.status_code == 413


@pytest.mark.parametrize(("body", "words"), [
    ({"profile": "no-such-wire"}, ["unknown built-in profile", "no-such-wire"]),
    ({"profile": "stiff-035", "diameter_mm": -1}, ["diameter_mm"]),
    ({"name": "x"}, ["profile"])])
def test_bad_builtin_profile_is_422(service, body, words):
    response = service.client.put("/api/config/guidewire", json=body, headers=service.auth(OP))
    assert response.status_code == 422, response.text
    for word in words:
        assert word in response.json()["detail"]


def test_guidewire_wrong_content_type_is_415(service):
    response = _post_raw(service, "/api/config/guidewire", b"<xml/>", "PUT", "application/xml")
    assert response.status_code == 415
    assert "text/csv" in response.json()["detail"]


@pytest.mark.parametrize(("path", "body", "words"), [
    ("/api/config/calibration", {"mm_per_px": -1}, ["mm_per_px"]),
    ("/api/config/calibration", {}, ["exactly one"]),
    ("/api/config/calibration", {"mm_per_px": 0.4, "homography": [[1, 0, 0], [0, 1, 0],
                                                                  [0, 0, 1]]}, ["exactly one"]),
    ("/api/config/calibration", {"homography": [[1, 2, 3], [2, 4, 6], [0, 0, 1]]},
     ["singular"]),
    ("/api/config/calibration", {"homography": [[1, 0], [0, 1], [0, 0]]}, ["3x3"]),
    ("/api/config/segmentation", {"blur_ksize": 4}, ["blur_ksize", "odd"]),
    ("/api/config/segmentation", {"bogus": 1}, ["bogus", "unknown key"]),
    ("/api/config/segmentation", {"roadmap": "/etc/passwd"}, ["roadmap", "/api/config/roadmap"]),
    ("/api/config/segmentation", {"wire_threshold": 300}, ["wire_threshold"]),
    ("/api/config/safety", {"cf_limit_N": "x", "stop_on_limit": True}, ["cf_limit_N"]),
    ("/api/config/safety", {"cf_limit_N": 0, "stop_on_limit": True}, ["cf_limit_N"]),
    ("/api/config/safety", {"cf_limit_N": 0.3}, ["stop_on_limit"])])
def test_bad_configuration_is_422(service, path, body, words):
    before = service.client.get(path, headers=service.auth(OP)).json()
    response = service.client.put(path, json=body, headers=service.auth(OP))
    assert response.status_code == 422, response.text
    for word in words:
        assert word in response.json()["detail"]
    assert service.client.get(path, headers=service.auth(OP)).json() == before


def test_trial_state_conflicts_are_409(service):
    client, h = service.client, service.auth(OP)
    first = client.post("/api/trials", json=CREATE, headers=h).json()["id"]
    second = client.post("/api/trials", json=CREATE, headers=h).json()["id"]
    assert client.post(f"/api/trials/{first}/start", headers=h).status_code == 200
    try:
        again = client.post(f"/api/trials/{first}/start", headers=h)
        assert again.status_code == 409 and str(first) in again.json()["detail"]
        other = client.post(f"/api/trials/{second}/start", headers=h)
        assert other.status_code == 409 and str(first) in other.json()["detail"]
        deleting = client.delete(f"/api/trials/{first}", headers=h)
        assert deleting.status_code == 409
        assert client.post(f"/api/trials/{second}/stop", headers=h).status_code == 409
    finally:
        assert client.post(f"/api/trials/{first}/stop", headers=h).status_code == 200
    assert client.delete(f"/api/trials/{first}", headers=h).status_code == 204
    assert client.get(f"/api/trials/{first}", headers=h).status_code == 404


GARBAGE = [b"", b"null", b"0", b"[]", b'"x"', b"{}", b'{"x": {"y": [1, 2, {}]}}',
           b"\x00\x01\x02", b'{"insertion_mm_s": 1e400}', "{\"é\": \"ü\"}".encode()]


def test_no_garbage_gives_a_5xx(service):
    routes = [("POST", "/api/trials"), ("POST", "/api/robot/jog"),
              ("PUT", "/api/config/calibration"), ("PUT", "/api/config/segmentation"),
              ("PUT", "/api/config/safety"), ("PUT", "/api/config/guidewire")]
    for method, path in routes:
        for content in GARBAGE:
            for kind in ("application/json", "text/csv", "text/plain"):
                response = _post_raw(service, path, content, method, kind)
                assert 400 <= response.status_code < 500 or response.status_code in (200, 201), \
                    (method, path, content, kind, response.status_code, response.text)
                assert "detail" in response.json() or response.status_code < 300
    service.runtime.jog.stop()
