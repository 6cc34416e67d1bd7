"""Hatchling build hook: compile the balancer's C kernel (``toro_balance/_native``).

Runs for ``pip install .``, ``pip install -e .`` and wheel builds. Without a working C
compiler, or with ``TORO_BALANCE_NO_NATIVE=1``, it warns and builds the pure-Python
package: the numpy path then runs (``toro_balance.kernel.status()`` says why).
"""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface


class NativeKernelHook(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        if self.target_name != "wheel":
            return
        if os.environ.get("TORO_BALANCE_NO_NATIVE"):
            self.app.display_warning("toro-balance: TORO_BALANCE_NO_NATIVE set; numpy kernel only")
            return
        path = Path(self.root) / "toro_balance" / "_native" / "build.py"
        spec = importlib.util.spec_from_file_location("_toro_balance_native_build", path)
        assert spec is not None and spec.loader is not None
        builder = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(builder)
        # An editable install loads the library from the source tree; a wheel gets it
        # from a scratch directory (the checkout is left as it is).
        out_dir = builder.HERE if version == "editable" else Path(tempfile.mkdtemp())
        lib, message = builder.compile_kernel(out_dir)
        if lib is None:
            self.app.display_warning(
                f"toro-balance: the compiled kernel was not built ({message}); "
                "the numpy path will run"
            )
            return
        self.app.display_info(f"toro-balance: {message}")
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
        if version != "editable":
            build_data["force_include"][str(lib)] = f"toro_balance/_native/{lib.name}"
