"""A small fixed hand-made job: for golden files, plugin authors and quick looks.

``example_job()`` has 7 points in two passes (contact and transition points, different speeds,
a tool pointing straight down and tilted ones), joint values with both signs on axes 1, 4, 5 and 6,
and a change of configuration (wrist flip, shoulder back) where the second pass's transition
starts, so S/T and confdata take several values and that step becomes a joint move.  The joint
values do *not* reach the poses (no robot involved): it exercises formatting, not kinematics.
"""

from __future__ import annotations

import numpy as np

from .base import MM, PostJob, pose


def example_job(**overrides) -> PostJob:
    """The fixed example job (metres, radians; scan frame turned 30 deg about z in the base)."""
    from scipy.spatial.transform import Rotation
    p_scan = np.array([[0.000, 0.000, 0.150], [0.010, 0.000, 0.1497], [0.020, 0.000, 0.1487],
                       [0.030, 0.000, 0.1470], [0.030, 0.005, 0.1600], [0.030, 0.010, 0.1467],
                       [0.020, 0.010, 0.1483]])
    # tool straight down, then tilting about y and turning about z
    R = Rotation.from_euler("yzx", [[180, 0, 0], [176, 0, 0], [172, 5, 0], [169, 10, 2], [169, 15, 0],
                                     [169, 20, -3], [172, 25, 0]], degrees=True).as_matrix()
    T_base_scan = pose(Rotation.from_euler("z", [30], degrees=True).as_matrix(), np.array([[0.9, 0.1, 0.25]]))[0]
    T_scan_tcp = pose(R, p_scan)
    q_deg = np.array([[10, -80, 100, 5, 40, -20], [11, -79, 101, -3, 35, 5], [12, -78, 102, -12, 30, 28],
                      [13, -77, 103, -20, 25, 50], [14, -76, 104, 160, -25, -130], [-5, -75, 105, 170, -30, -110],
                      [-6, -74, 106, 175, -31, -95]], float)
    T_flange_tcp = pose(Rotation.from_euler("y", [15], degrees=True).as_matrix(), np.array([[0.0, 0.02, 0.18]]))[0]
    kw = dict(T_base_tcp=T_base_scan @ T_scan_tcp, kind=[1, 0, 0, 0, 1, 0, 0], pass_index=[0, 0, 0, 0, 1, 1, 1],
              q_rad=np.radians(q_deg), config=[0, 0, 0, 0, 5, 5, 5],
              tcp_speed_mps=[0.0, 0.02, 0.02, 0.021, 0.1, 0.02, 0.02],
              t_s=[0.0, 0.5, 1.0, 1.5, 1.8, 2.4, 2.9], robot="example", controller="",
              joint_names=tuple(f"joint_a{j + 1}" for j in range(6)), T_flange_tcp=T_flange_tcp,
              T_base_scan=T_base_scan, tool_mass_kg=2.5, tool_cog_m=[0.0, 0.0, 0.08], feed_mps=0.02,
              blend_m=0.5 * MM)
    kw.update(overrides)
    return PostJob(**kw)
