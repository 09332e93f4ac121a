"""Every protected route, table-driven: no token 401, an unknown token 401, a role without
the permission 403, the right role gets through (any status but 401/403). The one route
open without a token is the liveness answer of /api/health."""

import pytest

from lumenforce.service.auth import Role

V, OP, R = Role.viewer, Role.operator, Role.researcher
ALL = (V, OP, R)
NO_TRIAL = 987654  # no such trial: an authorised call gets a 404, never a 401/403
NO_IMAGE = 987653  # nor such a replay image

# (method, path, json body, roles allowed)
ROUTES = [
    ("GET", "/api/health", None, ALL),
    ("GET", "/api/trials", None, ALL),
    ("POST", "/api/trials", {"target": "RCCA", "guidewire": "g", "operator": "o"}, (OP,)),
    ("GET", f"/api/trials/{NO_TRIAL}", None, ALL),
    ("POST", f"/api/trials/{NO_TRIAL}/start", None, (OP,)),
    ("POST", f"/api/trials/{NO_TRIAL}/stop", None, (OP,)),
    ("DELETE", f"/api/trials/{NO_TRIAL}", None, (OP,)),
    ("GET", f"/api/trials/{NO_TRIAL}/summary", None, ALL),
    ("GET", f"/api/trials/{NO_TRIAL}/contacts.csv", None, (R,)),
    ("GET", f"/api/trials/{NO_TRIAL}/frames.csv", None, (R,)),
    ("GET", f"/api/trials/{NO_TRIAL}/resultant.csv", None, (R,)),
    ("GET", f"/api/trials/{NO_TRIAL}/robot.csv", None, (R,)),
    ("GET", f"/api/trials/{NO_TRIAL}/archive.zip", None, (R,)),
    ("GET", f"/api/trials/{NO_TRIAL}/replay", None, ALL),
    ("GET", f"/api/trials/{NO_TRIAL}/replay/images/{NO_IMAGE}", None, ALL),
    ("GET", "/api/reports/by-target", None, (R,)),
    ("GET", "/api/robot", None, ALL),
    ("POST", "/api/robot/jog", {"insertion_mm_s": 0.0, "rotation_deg_s": 0.0}, (OP,)),
    ("POST", "/api/robot/stop", None, ALL),
    ("POST", "/api/robot/estop", None, ALL),
    ("POST", "/api/robot/reset", None, (OP,)),
    ("GET", "/api/ft/tare", None, ALL),
    ("POST", "/api/ft/tare", {"duration_s": 0.2}, (OP,)),
    ("GET", "/api/config/calibration", None, ALL),
    ("PUT", "/api/config/calibration", {"mm_per_px": 0.4}, (OP,)),
    ("GET", "/api/config/guidewire", None, ALL),
    ("PUT", "/api/config/guidewire", {"profile": "stiff-035"}, (OP,)),
    ("GET", "/api/config/segmentation", None, ALL),
    ("PUT", "/api/config/segmentation", {"contact_distance_px": 3.0}, (OP,)),
    ("POST", "/api/config/roadmap", None, (OP,)),
    ("GET", "/api/config/roadmap", None, ALL),
    ("GET", "/api/config/roadmap/image", None, ALL),
    ("PUT", "/api/config/roadmap", None, (OP,)),
    ("PUT", "/api/config/calibration/file", None, (OP,)),
    ("POST", "/api/config/calibration/checkerboard", None, (OP,)),
    ("GET", "/api/config/safety", None, ALL),
    ("GET", "/api/config/guidewire/library", None, ALL),
    ("POST", "/api/config/persist", None, (OP,)),
    ("PUT", "/api/config/safety", {"cf_limit_N": 0.3, "stop_on_limit": True}, (OP,)),
]


def test_the_table_covers_every_api_route(service):
    """Every route of the OpenAPI schema is in the table (and documented there)."""
    paths = service.client.get("/openapi.json").json()["paths"]
    app_routes = {(m.upper(), p) for p, ops in paths.items() for m in ops}
    table = {(m, p.replace(str(NO_TRIAL), "{trial_id}").replace(str(NO_IMAGE), "{image_id}"))
             for m, p, _, _ in ROUTES}
    assert app_routes == table


@pytest.mark.parametrize(("method", "path", "body", "allowed"), ROUTES,
                         ids=[f"{m} {p}" for m, p, _, _ in ROUTES])
def test_route_auth(service, method, path, body, allowed):
    client = service.client
    no_token = client.request(method, path, json=body)
    if (method, path) == ("GET", "/api/health"):  # liveness only, nothing about the rig
        assert no_token.status_code == 200 and no_token.json() == {"status": "ok"}
    else:
        assert no_token.status_code == 401, no_token.text
        assert no_token.headers["www-authenticate"] == "Bearer"
        assert "token" in no_token.json()["detail"]
    unknown = client.request(method, path, json=body,
                             headers={"Authorization": "Bearer not-a-token-of-any-role"})
    assert unknown.status_code == 401
    for role in Role:
        response = client.request(method, path, json=body, headers=service.auth(role))
        if role in allowed:
            assert response.status_code not in (401, 403), (role, response.text)
            assert response.status_code < 500, (role, response.text)
        else:
            assert response.status_code == 403, (role, response.text)
            assert role.value in response.json()["detail"]
    service.runtime.jog.reset()  # the estop row latches it
    service.runtime.jog.stop()


def test_viewer_cannot_jog(service):
    response = service.client.post("/api/robot/jog", json={"insertion_mm_s": 1.0},
                                   headers=service.auth(Role.viewer))
    assert response.status_code == 403
    assert service.client.get("/api/robot", headers=service.auth(V)).json()["jog_active"] is False


def test_websocket_needs_a_token(service):
    from starlette.websockets import WebSocketDisconnect

    for url in ("/ws/live", "/ws/live?token=wrong"):
        with pytest.raises(WebSocketDisconnect) as closed:
            with service.client.websocket_connect(url):
                pass
        assert closed.value.code == 1008
