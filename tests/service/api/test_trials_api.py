"""A trial recorded through the API on the twin: create, start, jog, stop; the summary and
the per-target report agree with numbers computed here from the downloaded CSVs."""

import csv
import io
import json
import math
import time
import tomllib
import zipfile
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from lumenforce.devices.sim_ft import BiasDrift
from lumenforce.io.trial_files import (
    CONTACT_COLUMNS,
    FRAME_COLUMNS,
    RESULTANT_BIAS_COLUMNS,
    RESULTANT_COLUMNS,
    ROBOT_COLUMNS,
)
from lumenforce.service.auth import Role

OP, RES = Role.operator, Role.researcher


def _table(service, trial_id, name):
    response = service.client.get(f"/api/trials/{trial_id}/{name}.csv",
                                  headers=service.auth(RES))
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("text/csv")
    assert f"trial-{trial_id}-{name}.csv" in response.headers["content-disposition"]
    rows = list(csv.reader(io.StringIO(response.text)))
    return rows[0], rows[1:]


def _floats(header, rows, column):
    i = header.index(column)
    return [float(r[i]) for r in rows if r[i] not in ("", "nan")]


@pytest.fixture(scope="module")
def recorded(service):
    client, h = service.client, service.auth(OP)
    created = client.post("/api/trials", json={"target": "RCCA", "guidewire": "stiff-035",
                                               "operator": "A. Lab", "notes": "api test"},
                          headers=h)
    assert created.status_code == 201, created.text
    trial = created.json()
    assert trial["status"] == "created" and trial["frames"] == 0
    started = client.post(f"/api/trials/{trial['id']}/start", headers=h).json()
    assert started["status"] == "recording" and started["started_at"]
    assert client.get("/api/health", headers=h).json()["recording_trial"] == trial["id"]
    start_mm = client.get("/api/robot", headers=h).json()["insertion_mm"]
    t_start, deadline = time.monotonic(), time.monotonic() + 60.0
    while True:  # jog in for at least 2 s and until the robot has gone 8 mm in
        client.post("/api/robot/jog", json={"insertion_mm_s": 10.0}, headers=h)
        moved = client.get("/api/robot", headers=h).json()["insertion_mm"] - start_mm
        if moved > 8.0 and time.monotonic() - t_start >= 2.0:
            break
        assert time.monotonic() < deadline, f"the robot moved {moved:.1f} mm in 60 s"
        time.sleep(0.1)  # the dashboard's renewal cadence
    stopped = client.post(f"/api/trials/{trial['id']}/stop", headers=h).json()
    assert stopped["status"] == "stopped"
    client.post("/api/robot/stop", headers=h)
    return stopped


def test_trial_listing(service, recorded):
    listed = service.client.get("/api/trials", headers=service.auth(Role.viewer)).json()
    assert recorded["id"] in [t["id"] for t in listed]
    one = service.client.get(f"/api/trials/{recorded['id']}",
                             headers=service.auth(Role.viewer)).json()
    assert one == recorded
    assert one["frames"] > 0 and one["notes"] == "api test" and one["target"] == "RCCA"


def test_csv_columns_and_rows(service, recorded):
    trial_id = recorded["id"]
    header, frames = _table(service, trial_id, "frames")
    assert tuple(header[: len(FRAME_COLUMNS)]) == FRAME_COLUMNS
    assert len(frames) == recorded["frames"] > 0
    # the camera runs at 15 FPS: no frame is invented (a loaded machine may analyse fewer:
    # stale frames are dropped, not queued)
    recorded_s = (datetime.fromisoformat(recorded["stopped_at"])
                  - datetime.fromisoformat(recorded["started_at"])).total_seconds()
    assert 1 <= len(frames) <= 15.0 * recorded_s + 2
    header_c, _ = _table(service, trial_id, "contacts")
    assert tuple(header_c) == CONTACT_COLUMNS
    header_r, resultant = _table(service, trial_id, "resultant")
    assert tuple(header_r) == RESULTANT_COLUMNS
    t_ft = np.array([float(r[0]) for r in resultant])
    assert len(t_ft) >= 10 and np.allclose(np.diff(t_ft), 1 / 60)  # every 60 Hz sample
    # tared at the start ([ft_sensor] tare_on_start): every row carries the bias it was tared
    # by, the twin's sensor offset (BiasDrift's, plus a random walk of ~1e-3 N), and the
    # wire, free of the wall, loads the sensor with nothing: the tared forces average ~0
    bias = np.array([[float(r[header_r.index(c)]) for c in RESULTANT_BIAS_COLUMNS]
                     for r in resultant])
    assert np.ptp(bias, axis=0).max() == 0.0
    offset = np.array(BiasDrift().offset)  # walk over the service's first minute: ~0.004 N,
    assert np.abs(bias[0] - offset).max(initial=0) <= 0.1  # 0.04 N*mm; noise/sqrt(n) besides
    assert np.abs(bias[0, :3] - offset[:3]).max() < 0.01
    tared = np.array([[float(r[header_r.index(c)]) for c in ("fx_N", "fy_N", "fz_N")]
                      for r in resultant])
    assert np.abs(tared.mean(axis=0)).max() < 0.01
    raw_f = np.linalg.norm(tared + bias[:, :3], axis=1)  # raw = tared + bias: ~0.13 N
    assert np.median(raw_f) == pytest.approx(np.linalg.norm(offset[:3]), abs=0.02)
    tare = service.client.get("/api/ft/tare", headers=service.auth(Role.viewer)).json()
    assert np.allclose([tare["bias"][k] for k in ("fx_N", "fy_N", "fz_N", "tx_Nmm", "ty_Nmm",
                                                   "tz_Nmm")], bias[0], atol=1e-6)
    assert tare["samples"] >= 60 and tare["tared_unix_s"] is not None
    header_b, robot = _table(service, trial_id, "robot")
    assert tuple(header_b[: len(ROBOT_COLUMNS)]) == ROBOT_COLUMNS
    insertion = _floats(header_b, robot, "insertion_mm")
    assert len(insertion) > 10 and insertion[-1] > insertion[0] + 5.0  # it was jogged in


def test_summary_matches_the_csvs(service, recorded):
    trial_id = recorded["id"]
    summary = service.client.get(f"/api/trials/{trial_id}/summary",
                                 headers=service.auth(Role.viewer)).json()
    assert summary["trial_id"] == trial_id and summary["frames"] == recorded["frames"]
    header, frames = _table(service, trial_id, "frames")
    # a suspect frame's force counts in no summary figure (its model missed the wire)
    status = header.index("status")
    cf = _floats(header, [r for r in frames if r[status] != "suspect"], "max_f_N")
    if cf:
        assert summary["max_cf_N"] == pytest.approx(max(cf), rel=1e-6, abs=1e-9)
    header_r, resultant = _table(service, trial_id, "resultant")
    mags = [math.sqrt(float(r[1]) ** 2 + float(r[2]) ** 2 + float(r[3]) ** 2)
            for r in resultant]
    assert summary["resultant_max_N"] == pytest.approx(max(mags), rel=1e-6, abs=1e-9)
    lengths = _floats(header, frames, "length_mm")
    if lengths:
        assert summary["max_length_mm"] == pytest.approx(max(lengths), rel=1e-6)


def test_report_by_target(service, recorded):
    rows = service.client.get("/api/reports/by-target", headers=service.auth(RES)).json()
    rcca = next(r for r in rows if r["target"] == "RCCA")
    assert recorded["id"] in rcca["trial_ids"] and rcca["n_trials"] == len(rcca["trial_ids"])
    summary = service.client.get(f"/api/trials/{recorded['id']}/summary",
                                 headers=service.auth(RES)).json()
    if rcca["n_trials"] == 1:
        stats = rcca["metrics"]["resultant_max_N"]
        assert stats["n"] == 1 and stats["std"] is None
        assert stats["mean"] == pytest.approx(summary["resultant_max_N"])


def test_delete_removes_the_trial_and_its_data(service, recorded):
    client, h = service.client, service.auth(OP)
    other = client.post("/api/trials", json={"target": "other", "guidewire": "g",
                                             "operator": "o"}, headers=h).json()
    assert client.delete(f"/api/trials/{other['id']}", headers=h).status_code == 204
    assert client.get(f"/api/trials/{other['id']}/frames.csv",
                      headers=service.auth(RES)).status_code == 404


def test_a_tare_is_refused_while_the_estimate_shows_contact_unless_forced(service, monkeypatch):
    client, h = service.client, service.auth(OP)
    loop = service.runtime.loop
    free = client.post("/api/ft/tare", json={"duration_s": 0.3}, headers=h)
    assert free.status_code == 200, free.text  # the wire is free of the wall
    assert free.json()["warning"] == "" and free.json()["samples"] >= 18
    contact = "the live estimate shows 1 wall contact (max CF 0.120 N)"
    monkeypatch.setattr(loop, "contact_for_tare", lambda max_age_s: contact)
    refused = client.post("/api/ft/tare", json={"duration_s": 0.3}, headers=h)
    assert refused.status_code == 409 and contact in refused.json()["detail"]
    after = client.get("/api/ft/tare", headers=h).json()
    assert after["bias"] == free.json()["bias"]  # the old bias stays
    forced = client.post("/api/ft/tare", json={"duration_s": 0.3, "force": True}, headers=h)
    assert forced.status_code == 200 and contact in forced.json()["warning"]
    assert client.post("/api/ft/tare", json={"duration_s": 50.0},
                       headers=h).status_code == 422  # beyond [0.1, 10] s
    # a trial started while the wire touches records on, untared, with an alarm saying so
    trial = client.post("/api/trials", json={"target": "LSA", "guidewire": "stiff-035",
                                             "operator": "t", "notes": ""}, headers=h).json()
    assert client.post(f"/api/trials/{trial['id']}/start", headers=h).status_code == 200
    try:
        alarm = next(a for a in loop.alarms() if a["kind"] == "ft_tare")
        assert alarm["active"] and contact in alarm["message"]
        assert f"trial {trial['id']} started without a tare" in alarm["message"]
        assert client.get("/api/health", headers=h).json()["status"] == "ok"  # a warning
    finally:
        client.post(f"/api/trials/{trial['id']}/stop", headers=h)
    assert not next(a for a in loop.alarms() if a["kind"] == "ft_tare")["active"]  # its trial's


def test_the_archive_holds_the_whole_trial_and_the_settings_it_was_recorded_with(service,
                                                                               recorded):
    trial_id = recorded["id"]
    response = service.client.get(f"/api/trials/{trial_id}/archive.zip",
                                  headers=service.auth(RES))
    assert response.status_code == 200, response.text
    assert f"trial-{trial_id}.zip" in response.headers["content-disposition"]
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    stem = f"trial-{trial_id}"
    names = archive.namelist()
    images = sorted(n for n in names if n.startswith(f"{stem}/images/"))
    assert sorted(set(names) - set(images)) == sorted(
        f"{stem}/{name}" for name in ("contacts.csv", "frames.csv", "resultant.csv", "robot.csv",
                                      "summary.json", "trial.json", "config.json"))
    replay = service.client.get(f"/api/trials/{trial_id}/replay",
                                headers=service.auth(RES)).json()
    assert images == [f"{stem}/images/frame-{i['frame']:06d}.jpg" for i in replay["images"]]
    assert images and archive.read(images[0])[:3] == b"\xff\xd8\xff"  # JPEG files
    for table in ("contacts", "frames", "resultant", "robot"):  # the downloads, byte for byte
        download = service.client.get(f"/api/trials/{trial_id}/{table}.csv",
                                      headers=service.auth(RES)).text
        assert archive.read(f"{stem}/{table}.csv").decode() == download
    summary = service.client.get(f"/api/trials/{trial_id}/summary",
                                 headers=service.auth(RES)).json()
    assert json.loads(archive.read(f"{stem}/summary.json")) == summary
    assert json.loads(archive.read(f"{stem}/trial.json"))["id"] == trial_id
    config = json.loads(archive.read(f"{stem}/config.json"))
    assert config["rig_name"] == recorded["rig"]
    assert config["analysis"]["guidewire"]["profile"]
    assert config["rig"]["simulation"]["mm_per_px"] == 0.4  # this service's RIG.toml
    assert config["safety"]["cf_limit_N"] > 0
    every_byte = b"".join(archive.read(n) for n in archive.namelist())
    for role in (Role.viewer, OP, RES):  # no token is archived
        assert service.token(role).encode() not in every_byte


def test_the_replay_has_the_frames_drawn_the_images_and_the_trials_wall_map(service, recorded):
    trial_id = recorded["id"]
    viewer = service.auth(Role.viewer)
    replay = service.client.get(f"/api/trials/{trial_id}/replay", headers=viewer).json()
    frames = replay["frames"]
    assert len(frames) == recorded["frames"]
    assert all(f["type"] == "frame" and f["recording_trial"] == trial_id for f in frames)
    assert [f["t_s"] for f in frames] == sorted(f["t_s"] for f in frames)
    assert any(len(f.get("centerline_mm") or []) > 2 for f in frames)  # the overlay drawn
    # the images were taken at the live view's rate while it recorded (2 Hz here)
    recorded_s = (datetime.fromisoformat(recorded["stopped_at"])
                  - datetime.fromisoformat(recorded["started_at"])).total_seconds()
    assert 1 <= len(replay["images"]) <= 2.0 * recorded_s + 2
    first = replay["images"][0]
    image = service.client.get(f"/api/trials/{trial_id}/replay/images/{first['id']}",
                               headers=viewer).json()
    assert image["type"] == "image" and image["frame"] == first["frame"]
    assert image["jpeg_b64"] and image["mm_per_px_x"] > 0
    assert service.client.get(f"/api/trials/{trial_id}/replay/images/987654",
                              headers=viewer).status_code == 404
    assert replay["walls_mm"] and replay["cf_limit_N"] > 0
    header, contacts = _table(service, trial_id, "contacts")
    forces = _floats(header, contacts, "f_N")
    if forces:  # the trial's wall map holds its largest contact force
        assert replay["cf_map"]["max"]["f_N"] == pytest.approx(max(forces), rel=1e-6)
    else:
        assert replay["cf_map"]["max"] is None


def test_the_library_lists_the_profiles_and_persist_writes_the_settings_to_rig_toml(service):
    client, op = service.client, service.auth(OP)
    library = client.get("/api/config/guidewire/library", headers=service.auth(Role.viewer))
    by_name = {p["name"]: p for p in library.json()}
    assert "stiff-035" in by_name["zipwire-stiff-035"]["aliases"]
    assert by_name["super-stiff-035"]["measured_from_tip_mm"] == 80.0
    assert by_name["super-stiff-035"]["ei_profile"][-1][1] == pytest.approx(1848.8, abs=0.1)
    before = client.get("/api/config/safety", headers=op).json()
    try:
        assert client.put("/api/config/safety", json={"cf_limit_N": 0.21, "stop_on_limit": False},
                          headers=op).status_code == 200
        answer = client.post("/api/config/persist", headers=op)
        assert answer.status_code == 200, answer.text
        saved = answer.json()
        assert "safety.cf_limit_N" in saved["written"] and "--config" in saved["note"]
        rig = tomllib.loads(Path(saved["path"]).read_text())
        assert rig["safety"] == {"cf_limit_N": 0.21, "stop_on_limit": False}
        segmentation = client.get("/api/config/segmentation", headers=op).json()
        assert rig["segmentation"] == {k: v for k, v in segmentation.items()
                                       if v is not None and k != "roadmap"}  # None: unset
        assert client.post("/api/config/persist",
                           headers=service.auth(Role.viewer)).status_code == 403
    finally:
        client.put("/api/config/safety", json=before, headers=op)
