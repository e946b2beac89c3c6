#!/usr/bin/env python3
"""Generate code from the protocol sources (pivot.xml, pivot.dbc).

    gen.py c OUTDIR        MAVLink C headers -> OUTDIR/mavlink, cantools C -> OUTDIR/can
    gen.py python OUTDIR   the pymavlink dialect module -> OUTDIR/pivot_mavlink.py
    gen.py pymavlink [MODULE]
                           the dialect as pymavlink's own `pivot` (dialects/v20/pivot.py and
                           pivot.xml in the installed pymavlink), so that its tools load it:
                           mavlogdump.py --dialect pivot, mavproxy.py --dialect pivot;
                           MODULE: an already generated pivot_mavlink.py to install

The dialect includes common.xml; it is taken from the installed pymavlink,
so the generated code always matches the pymavlink the rig runs with.
Nothing generated is committed.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
XML = HERE / "pivot.xml"
DBC = HERE / "pivot.dbc"


def _staged_xml(tmp: Path) -> Path:
    import pymavlink

    defs = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for name in ("common.xml", "standard.xml", "minimal.xml"):
        src = defs / name
        if not src.exists():
            sys.exit(f"gen.py: {src} missing: is pymavlink installed with its dialect XML?")
        shutil.copy(src, tmp / name)
    shutil.copy(XML, tmp / "pivot.xml")
    return tmp / "pivot.xml"


def _mavgen(lang: str, xml: Path, out: Path) -> None:
    from pymavlink.generator import mavgen

    opts = mavgen.Opts(str(out), wire_protocol="2.0", language=lang, validate=True)
    if not mavgen.mavgen(opts, [str(xml)]):
        sys.exit(f"gen.py: mavgen failed on {XML}")


def gen_c(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as t:
        xml = _staged_xml(Path(t))
        mav_out = outdir / "mavlink"
        if mav_out.exists():
            shutil.rmtree(mav_out)
        _mavgen("C", xml, mav_out)
    can_out = outdir / "can"
    can_out.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, "-m", "cantools", "generate_c_source", "--database-name",
                    "pivot_can", "--no-floating-point-numbers", "-o", str(can_out), str(DBC)],
                   check=True, stdout=subprocess.DEVNULL)


def gen_python(outdir: Path) -> None:
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / "__init__.py").write_text('"""Generated from protocol/ by protocol/gen.py."""\n')
    with tempfile.TemporaryDirectory() as t:
        xml = _staged_xml(Path(t))
        tmp_out = Path(t) / "pivot_mavlink.py"
        _mavgen("Python3", xml, tmp_out)
        shutil.copy(tmp_out, outdir / "pivot_mavlink.py")


def install_pymavlink(module: Path | None) -> Path:
    """pymavlink's tools load a dialect NAME as pymavlink.dialects.v20.NAME (MAVLink 2,
    the default of mavlogdump and MAVProxy): the module and its XML go there."""
    import pymavlink

    dest = Path(pymavlink.__file__).parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory() as t:
        if module is None:
            module = Path(t) / "pivot.py"
            _mavgen("Python3", _staged_xml(Path(t)), module)
        try:
            shutil.copy(module, dest / "pivot.py")
            shutil.copy(XML, dest / "pivot.xml")
        except OSError as e:
            sys.exit(f"gen.py: cannot install the pivot dialect into {dest}: {e}")
    return dest / "pivot.py"


def main(argv: list[str]) -> int:
    if argv[1:2] == ["pymavlink"] and len(argv) in (2, 3):
        print(install_pymavlink(Path(argv[2]) if len(argv) == 3 else None))
        return 0
    if len(argv) != 3 or argv[1] not in ("c", "python"):
        print(__doc__, file=sys.stderr)
        return 2
    out = Path(argv[2])
    gen_c(out) if argv[1] == "c" else gen_python(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
