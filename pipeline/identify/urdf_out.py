"""A URDF with new inertial parameters and everything else untouched: only the ``<inertial>`` elements change.

The text is edited in place: each changed link's ``<inertial>...</inertial>`` (found with the byte offsets of an
expat parse, so comments, formatting, attribute order and every other element stay byte for byte) is replaced by
one with the body's new parameters. A body's own link gets its identified parameters minus the share of the links
rigidly attached to it, which keep theirs (:class:`~.bodies.Body`); its ``<inertial>`` keeps its ``rpy`` (the new
rotational inertia is written in that frame) and gets the new centre of mass as ``xyz``. Numbers are written in full
(``repr``): the file's model equals the parameters to the last bit Pinocchio parses.
"""

from __future__ import annotations

import xml.parsers.expat
from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ..errors import ModelError
from .bodies import Body, pseudo_inertia

__all__ = ["inertial_spans", "with_inertials"]


def inertial_spans(data: bytes) -> dict[str, tuple[int, int, bytes]]:
    """``{link: (start, end, indent)}``: byte span of each top-level link's ``<inertial>`` element and the
    whitespace before it on its line."""
    parser = xml.parsers.expat.ParserCreate()
    depth = 0
    link: str | None = None
    start: int | None = None
    out: dict[str, tuple[int, int, bytes]] = {}

    def begin(name: str, attrs: Mapping[str, str]) -> None:
        nonlocal depth, link, start
        depth += 1
        if depth == 2 and name == "link":
            link = attrs.get("name")
        elif depth == 3 and name == "inertial" and link is not None:
            start = parser.CurrentByteIndex

    def end(name: str) -> None:
        nonlocal depth, link, start
        if depth == 3 and name == "inertial" and link is not None and start is not None:
            stop = data.index(b">", parser.CurrentByteIndex) + 1
            line = data.rfind(b"\n", 0, start) + 1
            indent = data[line:start]
            out[link] = (start, stop, indent if not indent.strip() else b"")
            start = None
        elif depth == 2 and name == "link":
            link = None
        depth -= 1

    parser.StartElementHandler = begin
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as err:
        raise ModelError(f"URDF is not valid XML: {err}") from err
    return out


def _origin_rpy(data: bytes, span: tuple[int, int, bytes]) -> np.ndarray:
    """The ``rpy`` of an ``<inertial>``'s ``<origin>`` (zeros if none)."""
    import xml.etree.ElementTree as ET

    el = ET.fromstring(data[span[0] : span[1]]).find("origin")
    text = "0 0 0" if el is None else el.get("rpy", "0 0 0")
    try:
        rpy = np.array([float(x) for x in text.split()])
    except ValueError as err:
        raise ModelError(f"URDF: an inertial origin's rpy is not 3 numbers: {text!r}") from err
    return rpy if rpy.shape == (3,) else np.zeros(3)


def _inertial_text(own_link: pin.Inertia, rpy: np.ndarray, indent: bytes) -> bytes:
    """An ``<inertial>`` element of the link-frame inertia ``own_link`` with its axes rotated by ``rpy``."""
    R = pin.rpy.rpyToMatrix(*rpy)
    I = R.T @ np.asarray(own_link.inertia) @ R  # about the CoM, in the inertial frame
    c = np.asarray(own_link.lever)

    def f(x: float) -> str:
        return repr(float(x))

    sub = indent + b"  "
    return b"\n".join([
        b"<inertial>",
        sub + f'<origin xyz="{f(c[0])} {f(c[1])} {f(c[2])}" rpy="{f(rpy[0])} {f(rpy[1])} {f(rpy[2])}"/>'.encode(),
        sub + f'<mass value="{f(own_link.mass)}"/>'.encode(),
        sub + (f'<inertia ixx="{f(I[0, 0])}" ixy="{f(I[0, 1])}" ixz="{f(I[0, 2])}" iyy="{f(I[1, 1])}" '
               f'iyz="{f(I[1, 2])}" izz="{f(I[2, 2])}"/>').encode(),
        indent + b"</inertial>",
    ])


def with_inertials(xml: str, bodies: Sequence[Body], params: np.ndarray) -> str:
    """``xml`` with the own links of the free ``bodies`` given the parameters ``params (n_bodies, 10)`` (joint frame,
    the attached links' shares included, as identified). A body whose link has no ``<inertial>`` in ``xml`` is left
    as it is."""
    data = xml.encode("utf-8")
    spans = inertial_spans(data)
    edits: list[tuple[int, int, bytes]] = []
    for body, p in zip(bodies, params, strict=True):
        if not body.free or body.name not in spans:
            continue
        own = p - body.fixed
        if np.linalg.eigvalsh(pseudo_inertia(own))[0] <= 0:
            raise ModelError(f"link {body.name!r}: its parameters are not physically consistent; not written")
        inertia = body.placement.actInv(pin.Inertia.FromDynamicParameters(own))
        span = spans[body.name]
        edits.append((span[0], span[1], _inertial_text(inertia, _origin_rpy(data, span), span[2])))
    for start, stop, text in sorted(edits, reverse=True):
        data = data[:start] + text + data[stop:]
    return data.decode("utf-8")
