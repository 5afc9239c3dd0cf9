"""The OpenSense round trip with OpenSim itself: ``vimocap export --format sto`` read by OpenSim's
quaternion table, IMU Placer and IMU inverse kinematics (skipped where the ``opensim`` package,
in the ``bench`` extra, is absent).

The sensors' bodies are free bodies of a model built here, named as OpenSense expects
(``<body>_imu`` columns); with the documented ``sensor_to_opensim_rotations = (-90 deg, 0, 0)``
(Z-up ``I`` to OpenSim's Y-up ground) each body must turn, relative to the calibration frame,
as its sensor did: ``R_G(t) R_G(0)^T = X R_IS(t) R_IS(0)^T X^T`` with ``X = Rx(-90 deg)``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vimocap.export import export_sto
from vimocap.geometry import geodesic_angle, quat_to_matrix, rot_x

osim = pytest.importorskip("opensim", reason="the opensim package (pip install opensim; the bench extra) is not "
                                             "installed")
osim.Logger.removeFileSink()  # OpenSim would write opensim.log into the working directory

from test_export import SENSORS, make_result, smooth_poses  # noqa: E402

#: what docs/export.md tells OpenSense users to set for vimocap's Z-up frames
SENSOR_TO_OPENSIM = (-math.pi / 2, 0.0, 0.0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    T = 40
    result = make_result(smooth_poses(T, seed=3), np.arange(T) / 50.0)
    folder = tmp_path_factory.mktemp("opensense")
    return result, export_sto(result, folder / "orientations.sto"), folder


def test_opensim_reads_the_quaternion_table(exported):
    result, path, _ = exported
    table = osim.TimeSeriesTableQuaternion(str(path))
    assert list(table.getColumnLabels()) == [s[0] for s in SENSORS]
    assert table.getNumRows() == len(result.times)
    q = result.arrays["q_IS_virtual_wxyz"]
    got = np.array([[[table.getRowAtIndex(k).getElt(0, i).get(c) for c in range(4)] for i in range(len(SENSORS))]
                    for k in range(table.getNumRows())])
    np.testing.assert_allclose(got, q, atol=1e-12)  # w, x, y, z in that order
    np.testing.assert_allclose(np.array(table.getIndependentColumn()), result.times, atol=1e-12)


def _free_bodies_model(path, bodies):
    model = osim.Model()
    model.setName("free_bodies")
    for b in bodies:
        body = osim.Body(b, 1.0, osim.Vec3(0), osim.Inertia(0.1, 0.1, 0.1))
        model.addBody(body)
        model.addJoint(osim.FreeJoint(f"ground_{b}", model.getGround(), body))
    model.finalizeConnections()
    model.printToXML(str(path))


def _body_rotations(model_path, mot_path, bodies) -> np.ndarray:
    model = osim.Model(str(model_path))
    state = model.initSystem()
    table = osim.TimeSeriesTable(str(mot_path))
    labels = list(table.getColumnLabels())
    degrees = table.getTableMetaDataAsString("inDegrees") == "yes"
    coords = model.getCoordinateSet()
    out = []
    for k in range(table.getNumRows()):
        row = table.getRowAtIndex(k)
        for c, lab in enumerate(labels):
            co = coords.get(lab)
            rotational = co.getMotionType() == 1
            co.setValue(state, math.radians(row[c]) if degrees and rotational else row[c], False)
        model.realizePosition(state)
        frame = []
        for b in bodies:
            R = model.getBodySet().get(b).getTransformInGround(state).R().asMat33()
            frame.append([[R.get(i, j) for j in range(3)] for i in range(3)])
        out.append(frame)
    return np.array(out)


def test_imu_placer_and_imu_ik_take_the_file_as_it_is(exported):
    result, path, folder = exported
    bodies = [s[0].removesuffix("_imu") for s in SENSORS]
    _free_bodies_model(folder / "model.osim", bodies)
    placer = osim.IMUPlacer()
    placer.set_model_file(str(folder / "model.osim"))
    placer.set_orientation_file_for_calibration(str(path))
    placer.set_sensor_to_opensim_rotations(osim.Vec3(*SENSOR_TO_OPENSIM))
    assert placer.run(False)
    placer.getCalibratedModel().printToXML(str(folder / "calibrated.osim"))
    ik = osim.IMUInverseKinematicsTool()
    ik.set_model_file(str(folder / "calibrated.osim"))
    ik.set_orientations_file(str(path))
    ik.set_sensor_to_opensim_rotations(osim.Vec3(*SENSOR_TO_OPENSIM))
    ik.set_results_directory(str(folder / "ik"))
    ik.set_time_range(0, float(result.times[0]))
    ik.set_time_range(1, float(result.times[-1]))
    assert ik.run(False)
    R_G = _body_rotations(folder / "calibrated.osim", folder / "ik" / "ik_orientations.mot", bodies)
    R_IS = quat_to_matrix(result.arrays["q_IS_virtual_wxyz"])
    X = rot_x(-math.pi / 2)
    expect = X @ R_IS @ np.swapaxes(R_IS[:1], -1, -2) @ X.T
    got = R_G @ np.swapaxes(R_G[:1], -1, -2)
    assert R_G.shape == expect.shape
    err = np.degrees(geodesic_angle(got, expect))
    assert err.max() < 0.1, f"OpenSim IMU IK differs from the sensors' motion by up to {err.max():.3g} deg"
