"""Build hook: compiles the recorder's native fast path (src/proto_probe/native/_native.c) into the wheel.

The extension is optional.  When there is no C compiler (or ``PROTO_PROBE_NATIVE=0`` is set
at build time), the build says so in one warning line and the package is pure Python: the
recorder then takes its Python path, which records exactly the same, only slower (see
docs/recorder.md).  An editable install builds the module in place, next to its source, so
that ``src`` on the path (the tests, the recorder process) finds it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

SOURCE = Path("src") / "proto_probe" / "native" / "_native.c"


def compile_native(root: Path, out_dir: Path) -> Path:
    """Compile the extension into ``out_dir``/proto_probe/ and return the module's path."""
    from setuptools import Distribution, Extension
    from setuptools.command.build_ext import build_ext

    ext = Extension("proto_probe.native._native", [str(root / SOURCE)], extra_compile_args=["-O2", "-std=c99"])
    dist = Distribution({"name": "proto-probe", "ext_modules": [ext]})
    cmd = build_ext(dist)
    cmd.build_lib = str(out_dir)
    with tempfile.TemporaryDirectory() as tmp:
        cmd.build_temp = tmp
        cmd.ensure_finalized()
        cmd.run()
    return Path(cmd.get_ext_fullpath("proto_probe.native._native"))


class NativeBuildHook(BuildHookInterface):  # type: ignore[type-arg]
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        if self.target_name != "wheel" or os.environ.get("PROTO_PROBE_NATIVE") == "0":
            return
        root = Path(self.root)
        editable = version == "editable"
        out_dir = root / "src" if editable else Path(self.directory) / "native"
        try:
            module = compile_native(root, out_dir)
        except Exception as exc:  # no compiler, no headers: the pure-Python path
            self.app.display_warning(
                f"proto-probe: native fast path not built ({type(exc).__name__}: {exc}); "
                "the recorder will use its pure-Python path"
            )
            return
        build_data["pure_python"] = False
        build_data["infer_tag"] = True
        if not editable:
            build_data["force_include"][str(module)] = f"proto_probe/native/{module.name}"
