"""Independent check of automoma's kinematics: load a URDF automoma wrote with pinocchio and compare
link poses and the tip's world-aligned frame Jacobian with the values automoma computed.

usage: pinocchio_check.py MODEL.urdf SAMPLES.json
Prints the worst errors as JSON; exits 1 when any exceeds its tolerance.
"""
import json
import sys

import numpy as np
import pinocchio as pin

TOL_M, TOL_ROT, TOL_JAC = 1e-9, 1e-9, 1e-8


def main() -> int:
    urdf, samples_path = sys.argv[1], sys.argv[2]
    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    with open(samples_path) as f:
        d = json.load(f)
    worst = {"translation_m": 0.0, "rotation": 0.0, "jacobian": 0.0, "samples": len(d["samples"]), "frames": 0}
    for s in d["samples"]:
        q = pin.neutral(model)
        for name, v in s["q"].items():
            j = model.joints[model.getJointId(name)]
            assert j.nq == 1, f"joint {name} has nq={j.nq}"
            q[j.idx_q] = v
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        for link, pose in s["poses"].items():
            m = data.oMf[model.getFrameId(link)]
            worst["translation_m"] = max(worst["translation_m"], float(np.linalg.norm(m.translation - np.array(pose[:3]))))
            worst["rotation"] = max(worst["rotation"], float(np.abs(m.rotation - np.array(pose[3:]).reshape(3, 3)).max()))
            worst["frames"] += 1
        jac = pin.computeFrameJacobian(model, data, q, model.getFrameId(s["tip"]), pin.LOCAL_WORLD_ALIGNED)
        ours = np.array(s["jacobian"])
        for c, name in enumerate(d["joints"]):
            col = model.joints[model.getJointId(name)].idx_v
            worst["jacobian"] = max(worst["jacobian"], float(np.abs(jac[:, col] - ours[:, c]).max()))
    print(json.dumps(worst))
    ok = worst["translation_m"] < TOL_M and worst["rotation"] < TOL_ROT and worst["jacobian"] < TOL_JAC and worst["frames"] > 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
