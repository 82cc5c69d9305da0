"""Cone geometry (core/cones.py) and the contact cases (core/contact_cases.py)."""

from __future__ import annotations

import numpy as np
import pytest

from foot_contact_physics.core.cones import (
    friction_pyramid,
    pivot_location,
    velocity_cone_normals,
)
from foot_contact_physics.core.contact_cases import ContactPoint, build_layout, load_case
from foot_contact_physics.core.presets import PresetError, preset_path

Z = np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("mu", [0.0, 0.3, 0.8, 1.5])
@pytest.mark.parametrize("sides", [3, 4, 8])
def test_friction_generators_are_unit_at_atan_mu(mu, sides):
    gen = friction_pyramid(mu, sides, yaw=0.7)
    assert gen.shape == (3, sides)
    np.testing.assert_allclose(np.linalg.norm(gen, axis=0), 1.0)
    np.testing.assert_allclose(np.arccos(gen.T @ Z), np.arctan(mu), atol=1e-12)


def test_friction_pyramid_forces_obey_coulomb():
    rng = np.random.default_rng(0)
    mu = 0.8
    gen = friction_pyramid(mu, 4, yaw=rng.uniform(-np.pi, np.pi))
    f = gen @ rng.uniform(0.0, 10.0, size=(4, 1000))
    assert (f[2] >= 0).all()
    assert (np.linalg.norm(f[:2], axis=0) <= mu * f[2] + 1e-12).all()


def test_half_space_cone_is_one_row():
    np.testing.assert_array_equal(velocity_cone_normals(180.0, 4), [[0.0, 0.0, 1.0]])


@pytest.mark.parametrize("opening", [20.0, 40.0, 90.0])
def test_velocity_pyramid_allows_lift_and_its_surface_not_slide(opening):
    sides, yaw = 4, 0.3
    V = velocity_cone_normals(opening, sides, yaw)
    assert V.shape == (sides, 3)
    assert (V @ Z > 0).all()  # lifting off is inside
    half = np.radians(opening) / 2
    for i in range(sides):
        t = np.array([np.cos(yaw + 2 * np.pi * i / sides), np.sin(yaw + 2 * np.pi * i / sides), 0.0])
        surface = np.cos(half) * Z + np.sin(half) * t
        rates = V @ surface
        assert abs(rates[i]) < 1e-12  # on facet i
        assert (np.delete(rates, i) > 0).all()
        assert V[i] @ t < 0  # sliding along t without lifting leaves the cone


def test_pivot_is_the_hull_centroid_in_any_frame():
    rng = np.random.default_rng(1)
    square = np.array([[x, y, 0.0] for x in np.linspace(0, 0.1, 5) for y in (0.0, 0.1)])
    square = np.concatenate([square, [[0.0, 0.05, 0.0], [0.1, 0.05, 0.0]]])
    c = pivot_location(square, near=np.array([0.05, 0.05, 0.0]), radius=1.0)
    np.testing.assert_allclose(c, [0.05, 0.05, 0.0], atol=1e-12)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    offset = rng.normal(size=3)
    c2 = pivot_location(square @ q.T + offset, near=q @ [0.05, 0.05, 0.0] + offset, radius=1.0)
    np.testing.assert_allclose(c2, q @ c + offset, atol=1e-12)
    # only the points within the radius count: here (0.1, 0.1) and (0.075, 0.1), too few for a hull
    near = pivot_location(square, near=np.array([0.1, 0.1, 0.0]), radius=0.03)
    np.testing.assert_allclose(near, [0.0875, 0.1, 0.0], atol=1e-12)


def _foot(joint: int, foot: str) -> list[ContactPoint]:
    pts = [
        ContactPoint(joint, [x, y, 0.0], f"{foot}c{i}", foot, "contact")
        for i, (x, y) in enumerate([(-0.05, -0.04), (0.2, -0.04), (0.2, 0.04), (-0.05, 0.04)])
    ]
    pts.append(ContactPoint(joint, [0.2, 0.0, 0.0], f"{foot}toe", foot, "toe"))
    pts.append(ContactPoint(joint, [-0.05, 0.0, 0.0], f"{foot}heel", foot, "heel"))
    for i, x in enumerate(np.linspace(-0.05, 0.2, 6)):
        for y in (-0.04, 0.04):
            pts.append(ContactPoint(joint, [x, y, 0.0], f"{foot}b{i}{y > 0}", foot, "boundary"))
    return pts


def test_the_four_cases_place_their_cones():
    points = _foot(3, "left") + _foot(5, "right")
    rows = {}
    for name in ("case1", "case2", "case3", "case4"):
        case = load_case(name)
        layout = build_layout(points, case)
        kinds = {
            (s.opening_deg == 180.0, s.source in layout.toe or s.source in layout.heel) for s in layout.sites
        }
        rows[name] = layout.n_rows
        if name == "case1":
            assert kinds == {(False, True), (True, False)}  # pyramids at pivots, half-spaces on the boundary
            assert layout.n_rows == 2 * (2 * case.pivot_sides + 12)
        if name == "case2":
            assert kinds == {(False, False)}
            np.testing.assert_allclose(layout.sites[0].opening_deg, 2 * np.degrees(np.arctan(case.mu)))
            assert len(layout.sites) == 8
        if name == "case3":
            assert kinds == {(False, True)} and len(layout.sites) == 4
        if name == "case4":
            assert kinds == {(True, False)}
            assert 0 < len(layout.sites) < 24  # only the boundary samples near toe and heel
    assert rows["case3"] < rows["case1"]


def test_pivot_sits_at_the_centroid_of_nearby_boundary_points():
    layout = build_layout(_foot(3, "left"), load_case("case1"))
    toe_site = next(s for s in layout.sites if s.source == layout.toe[0])
    assert toe_site.opening_deg < 45.0
    case = load_case("case1")
    assert np.linalg.norm(toe_site.local - layout.points[layout.toe[0]].local) <= case.pivot_radius
    assert -0.05 <= toe_site.local[0] <= 0.2 and abs(toe_site.local[1]) < 1e-12


def test_case_schema_names_the_wrong_key(tmp_path):
    bad = tmp_path / "bad.toml"
    text = preset_path("cases", "case1").read_text()
    bad.write_text(text.replace("opening_deg = 40.0", "opening_degs = 40.0"))
    with pytest.raises(PresetError, match="opening_degs"):
        load_case(bad)
    bad.write_text(text.replace("sides = 4       #", 'sides = "four"  #'))
    with pytest.raises(PresetError, match=r"friction\.sides"):
        load_case(bad)


def test_a_point_on_a_frame_is_kept_on_its_joint():
    import pinocchio as pin

    model = pin.buildSampleModelHumanoid()
    frame = model.getFrameId("rleg_wrist2_body")
    p = ContactPoint.on_frame(model, frame, [0.1, 0.2, 0.3], "p", "right", "contact")
    assert p.joint == model.frames[frame].parentJoint
    np.testing.assert_allclose(p.local, model.frames[frame].placement.act(np.array([0.1, 0.2, 0.3])))


def test_layout_needs_toe_and_heel():
    points = [p for p in _foot(3, "left") if p.kind != "toe"]
    with pytest.raises(ValueError, match="toe"):
        build_layout(points, load_case("case1"))
