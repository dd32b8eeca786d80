"""Times pinocchio on a URDF for the FK bench: all-frames forward kinematics and one frame Jacobian.

usage: pinocchio_fk.py MODEL.urdf TCP_FRAME
Prints JSON with nanoseconds per call (each call crosses the Python/C++ boundary once).
"""
import json
import sys
import timeit

import numpy as np
import pinocchio as pin

model = pin.buildModelFromUrdf(sys.argv[1])
data = model.createData()
frame = model.getFrameId(sys.argv[2])
rng = np.random.default_rng(0)
qs = [pin.randomConfiguration(model) for _ in range(64)]
n = 20000


def fk():
    for q in qs:
        pin.framesForwardKinematics(model, data, q)


def jac():
    for q in qs:
        pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)


def noop():
    for q in qs:
        pin.neutral  # the loop and attribute access alone


reps = n // len(qs)
best = lambda f: min(timeit.repeat(f, number=reps, repeat=5)) / (reps * len(qs)) * 1e9
loop = best(noop)
print(json.dumps({"fk_all_frames_ns": best(fk), "frame_jacobian_ns": best(jac), "python_loop_ns": loop, "nq": model.nq, "frames": model.nframes}))
