"""What a threshold-sized torque costs in null-space acceleration, per joint, at the home posture.

For each robot, the :class:`~ftc_opt.detection.probing.ActiveProbe`'s amplitude p_j (the
observer's default thresholds, ``active_probe`` 1.2) and the least-norm null-space
acceleration p_j / ‖N A e_j‖ that meets it (N = I − J⁺J, the hand task's null space), at the
robot's home posture, at rest.

    python experiments/probe_authority.py --out results/tuning/isolation_wide/probe_authority.json
"""

from __future__ import annotations

import ftc_opt  # noqa: F401  # isort: skip  (first: it pins OpenBLAS's kernels, ftc_opt._blas)
import argparse
from pathlib import Path

import numpy as np

from ftc_opt import atomic
from ftc_opt.app.provenance import provenance
from ftc_opt.detection import ActiveProbe, IsolationSettings
from ftc_opt.model.robot import load_robot
from ftc_opt.model.state import RobotState


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--active-probe", type=float, default=1.2)
    args = ap.parse_args(argv)
    out: dict[str, object] = {"active_probe": args.active_probe}
    for name in ("humanoid_arm", "panda"):
        robot = load_robot(name)
        probe = ActiveProbe(robot, IsolationSettings(active_probe=args.active_probe), 0.002)
        st = RobotState(robot).update(robot.home, np.zeros(robot.nq))
        auth = probe.authority(st)
        out[name] = {
            "joints": list(robot.joint_names),
            "amplitude_nm": [round(float(x), 3) for x in probe.amplitude],
            "authority_kgm2": [round(float(x), 4) for x in auth],
            "least_norm_acceleration": [round(float(x), 1) for x in probe.amplitude / auth],
        }
    out.update(provenance())
    atomic.write_json(args.out, out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
