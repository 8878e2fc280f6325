"""Types of the compiled record scan (``_scan.c``); call it through :func:`pipeline.io.container.record_heads`."""

from typing import Any as Buffer

def record_heads(buf: Buffer, op: Buffer, start: Buffer, end: Buffer, cid: Buffer, t: Buffer, /
                 ) -> tuple[int, int, int]: ...
