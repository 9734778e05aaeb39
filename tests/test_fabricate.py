import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import hexframe as hf
from hexframe.fabricate import class_labels, cut_list, node_schedule, node_types
from hexframe.surface import examples


def _stars(directions: list[np.ndarray]) -> hf.Frame:
    """One 3-strut node per entry (at x = 10 k), each with three leaf nodes along the given unit directions."""
    nodes, struts = [], []
    for k, d in enumerate(directions):
        c = np.array([10.0 * k, 0.0, 0.0])
        base = len(nodes)
        nodes.append(c)
        for j in range(3):
            nodes.append(c + 2.0 * d[j])
            struts.append((base, base + 1 + j))
    n = len(nodes)
    return hf.Frame(np.array(nodes), np.zeros((n, 2)), np.array(struts), np.zeros((0, 6)), np.zeros(n, bool))


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


CHIRAL = _unit([[1.0, 0.0, -0.3], [-0.3, 1.0, -0.4], [-0.8, -0.9, -0.2]])  # three different angles, not coplanar


def test_class_labels():
    assert class_labels(0) == []
    assert class_labels(3) == ["A", "B", "C"]
    labels = class_labels(30)
    assert labels[25:28] == ["Z", "AA", "AB"]
    assert len(set(class_labels(800))) == 800


def test_cut_list_counts_totals_and_empty_class():
    targets = np.array([10.0, 20.0, 30.0])
    assignment = np.array([0, 0, 2, 2, 2])
    lengths = np.array([10.05, 9.96, 30.0, 30.08, 29.92])
    rows = cut_list(targets, assignment, lengths)
    assert [r["label"] for r in rows] == ["A", "B", "C"]
    assert [r["count"] for r in rows] == [2, 0, 3]
    np.testing.assert_allclose([r["total_length"] for r in rows], [20.0, 0.0, 90.0])
    np.testing.assert_allclose([rows[0]["min_actual"], rows[0]["max_actual"]], [9.96, 10.05])
    assert np.isnan(rows[1]["min_actual"]) and np.isnan(rows[1]["max_actual"])


def test_node_schedule_directions_and_angles_match_slow_loop():
    frame = hf.tessellate(examples.thesis(), layout="thesis", num=12)
    sch = node_schedule(frame)
    for i in range(frame.n_nodes):
        ids = [k for k in range(frame.n_struts) if i in frame.struts[k]][:3]
        assert sch["struts"][i][: len(ids)].tolist() == ids
        for col, k in enumerate(ids):
            a, b = frame.struts[k]
            other = b if a == i else a
            d = frame.nodes[other] - frame.nodes[i]
            np.testing.assert_allclose(sch["directions"][i, col], d / np.linalg.norm(d), atol=1e-12)
        if len(ids) == 3:
            d = sch["directions"][i]
            want = [np.degrees(np.arccos(np.clip(d[p] @ d[q], -1, 1))) for p, q in ((0, 1), (1, 2), (0, 2))]
            np.testing.assert_allclose(sch["angles"][i], want, atol=1e-9)


def test_rotated_and_reordered_copies_are_one_type_and_the_mirror_another():
    rng = np.random.default_rng(7)
    dirs = []
    for _ in range(6):
        r = Rotation.random(random_state=rng).as_matrix()
        dirs.append((CHIRAL @ r.T)[rng.permutation(3)])
    mirror = CHIRAL * np.array([1.0, 1.0, -1.0])
    for _ in range(3):
        r = Rotation.random(random_state=rng).as_matrix()
        dirs.append((mirror @ r.T)[rng.permutation(3)])
    t = node_types(_stars(dirs), tol=0.5)
    centres = np.arange(0, 4 * len(dirs), 4)
    lab = t["labels"][centres]
    assert len(set(lab[:6])) == 1 and len(set(lab[6:])) == 1 and lab[0] != lab[6]
    three = [ty for ty in t["types"] if ty["degree"] == 3]
    assert sorted(ty["count"] for ty in three) == [3, 6]
    assert {ty["chirality"] for ty in three} == {-1, 1}
    assert t["by_degree"]["3"] == 2 and t["by_degree"]["1"] == 1  # the leaves: one type of 1-strut node


def test_mirror_symmetric_node_equals_its_mirror():
    sym = _unit([[1.0, 0.0, -0.3], [-0.5, 0.866, -0.3], [-0.5, -0.866, -0.6]])  # two equal angles
    t = node_types(_stars([sym, sym * np.array([1.0, -1.0, 1.0])]), tol=0.5)
    assert t["labels"][0] == t["labels"][4]
    assert next(ty for ty in t["types"] if ty["degree"] == 3)["chirality"] == 0


def test_angle_tolerance_separates_and_groups():
    a = CHIRAL
    r = Rotation.from_rotvec([0.0, 0.0, np.radians(1.0)]).as_matrix()  # bend one strut by 1 degree
    b = a.copy()
    b[0] = r @ a[0]
    frame = _stars([a, b])
    assert node_types(frame, tol=0.2)["by_degree"]["3"] == 2
    assert node_types(frame, tol=2.0)["by_degree"]["3"] == 1


def test_planar_honeycomb_types_and_members_within_tolerance_of_their_leader():
    frame = hf.tessellate(examples.plane((1000.0, 800.0)), cells=(5, 4))
    t = node_types(frame, tol=0.5)
    interior = frame.degree() == 3
    assert len(set(t["labels"][interior])) <= 2  # regular planar cells: every interior node alike (up to aspect)
    ang = np.sort(hf.metrics.node_angles(frame.nodes, frame.struts), axis=1)
    for ty in t["types"]:
        if ty["degree"] != 3:
            continue
        members = np.flatnonzero(t["labels"] == ty["type"] - 1)
        assert (np.abs(ang[members] - ang[ty["leader"]]) <= 0.5 + 1e-9).all()
    assert sum(ty["count"] for ty in t["types"]) == frame.n_nodes
    assert [ty["count"] for ty in t["types"]] == sorted((ty["count"] for ty in t["types"]), reverse=True)


def test_node_types_rejects_bad_tolerance():
    frame = _stars([CHIRAL])
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(hf.SettingsError, match="node tolerance"):
            node_types(frame, tol=bad)


def test_connector_mesh_is_a_watertight_hub_with_arms():
    pytest.importorskip("trimesh")
    pytest.importorskip("manifold3d")
    from hexframe.fabricate import connector_mesh

    mesh = connector_mesh(np.vstack([CHIRAL, [np.nan] * 3]), hub_radius=6.0, arm_radius=4.0, arm_length=25.0)
    assert mesh.is_watertight and mesh.volume > 0
    hub = 4.0 / 3.0 * np.pi * 6.0**3
    arm = np.pi * 4.0**2 * 25.0
    assert hub < mesh.volume < hub + 3 * arm  # the arms overlap the hub, so less than the plain sum
    far = mesh.vertices[np.linalg.norm(mesh.vertices, axis=1) > 24.0]
    ends = far / np.linalg.norm(far, axis=1, keepdims=True)
    for d in CHIRAL:  # each arm ends along its strut direction
        assert (ends @ d > 0.97).any()
