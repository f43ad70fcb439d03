"""Keep third-party runtimes offline: nothing skinrender runs may phone home.

ONNX Runtime 1.29 and later (the BlazeFace detector and open-rppg's networks run on it) ship 1DS telemetry on Linux:
without an opt-out, creating its environment sends DNS queries for ``mobile.events.data.microsoft.com`` (seen with
strace on onnxruntime 1.32). Its documented full opt-out on non-Windows platforms is the environment variable
``ORT_DISABLE_TELEMETRY=1``, read once, before ONNX Runtime initialises (microsoft/onnxruntime pull request 27379,
"Add POSIX telemetry"); ``onnxruntime.disable_telemetry_events()`` only suppresses later events. :func:`keep_offline`
sets the variable and, if ONNX Runtime is already loaded, also calls that function. Every module that imports
onnxruntime or open-rppg calls it first; ``tests/test_offline.py`` runs face detection, the learned mask and the observer
under strace and fails on any network connection or name lookup.
"""

from __future__ import annotations

import os
import sys

__all__ = ["keep_offline"]


def keep_offline() -> None:
    """Opt out of ONNX Runtime's telemetry before it initialises (module docstring). Idempotent and cheap."""
    os.environ["ORT_DISABLE_TELEMETRY"] = "1"
    ort = sys.modules.get("onnxruntime")
    if ort is not None and hasattr(ort, "disable_telemetry_events"):
        ort.disable_telemetry_events()
