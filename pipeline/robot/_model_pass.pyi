"""Types of the compiled passes (``_model_pass.cpp``); call them through :mod:`pipeline.robot.passes`."""

from typing import Any as Buffer

import pinocchio as pin

class ModelPass:
    nq: int
    nv: int
    def __init__(self, model: pin.Model) -> None: ...
    def terms(self, F: int, q: Buffer, v: Buffer, nj: int, joints: Buffer, jacobians: bool, M: Buffer, h: Buffer,
              J: Buffer, H: Buffer, A: Buffer, /) -> None: ...
    def coriolis(self, F: int, q: Buffer, v: Buffer, Cv: Buffer, CTv: Buffer, /) -> None: ...

def frame_terms(model: pin.Model, data: pin.Data, q: Buffer, v: Buffer, n: int, frames: Buffer, rows: Buffer, m: int,
                M: Buffer, h: Buffer, J: Buffer, d: Buffer, /) -> None: ...
def placements(model: pin.Model, data: pin.Data, n: int, frames: Buffer, H: Buffer, /) -> None: ...
