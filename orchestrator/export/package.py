"""``onoff-cosim export-controller``: the export folder, written whole or not at all.

The folder holds the C library of the planned controller (:mod:`.controller`), its
figures (``export.json``: RAM, ROM, flags, the plan it was made for) and, unless left out,
the controller FMUs (FMI 3.0 and FMI 2.0, :mod:`.fmu`). It is written beside its final
name and renamed into place; a folder there is replaced only if it is an earlier export
(it holds ``export.json``) or empty."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from ..errors import UserError
from .controller import (
    MODE_NAMES,
    ControllerPlan,
    c_identifier,
    config_header,
    copy_fixed_sources,
    measure,
    plan_header,
    plan_source,
)

__all__ = ["MANIFEST", "export_controller"]

#: The file that marks a folder as an export (and holds its figures).
MANIFEST = "export.json"


def check_out_dir(out: Path) -> None:
    """An --out the export may write: absent, empty, or an earlier export."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UserError(f"--out {out}: not a folder; name a folder for the export")
    if out.is_dir() and any(out.iterdir()) and not (out / MANIFEST).is_file():
        held = ", ".join(sorted(p.name for p in out.iterdir())[:4])
        raise UserError(f"--out {out}: the folder holds files ({held}) but no {MANIFEST}; name an empty or new folder")


def export_controller(
    out: str | os.PathLike, name: str, plan: ControllerPlan, *, about: dict, fmus: bool = True
) -> dict:
    """Write the export of ``plan`` to ``out`` and return its summary (files, figures)."""
    out = Path(out)
    check_out_dir(out)
    plan.check()
    ident = c_identifier(name)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.{os.getpid()}.", suffix=".partial", dir=out.parent))
    try:
        updates = plan.updates()
        times, updates_at = list(plan.measurement_times), list(plan.update_times)
        what = f"The planned ON-OFF controller of {name}: measurements at {times}, updates at {updates_at}"
        copy_fixed_sources(tmp)
        (tmp / "onoff_config.h").write_text(config_header(plan, updates), encoding="utf-8")
        (tmp / f"{ident}_plan.h").write_text(plan_header(ident), encoding="utf-8")
        (tmp / f"{ident}_plan.c").write_text(plan_source(ident, plan, updates, what), encoding="utf-8")
        figures, identity = measure(tmp, ident), plan.identity()
        built = _build_fmus(tmp, ident, plan, what, identity) if fmus else {}
        summary = {**about, "name": ident, "plan": identity, **figures.to_json(), "fmus": built}
        summary["modes"] = [{"step": u["step"], "inputs": u["inputs"], "mode": MODE_NAMES[u["mode"]]} for u in updates]
        d = plan.interim
        summary["interim"] = None if d is None else {
            "measurement": d.measure_step, "inputs": [d.first_step, d.update_step - 1], "intervals": len(d.choices)
        }  # fmt: skip
        summary["files"] = sorted(p.name for p in tmp.iterdir()) + [MANIFEST]
        (tmp / MANIFEST).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        _replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {**summary, "out": str(out)}


def _build_fmus(folder: Path, ident: str, plan: ControllerPlan, what: str, plan_id: dict) -> dict:
    """The controller FMUs (FMI 3.0, then 2.0) from the export's C files."""
    from onoff_cosim.plant_fmu import FMUBuildError, build_fmu

    from .fmu import write_model_folder

    built = {}
    with tempfile.TemporaryDirectory(prefix="onoff-ctrl-fmu-") as work:
        source = Path(work) / "model"
        identifier = write_model_folder(source, folder, ident, plan.model, what, plan_id)
        for version, file in ((3, f"{identifier}.fmu"), (2, f"{identifier}-fmi2.fmu")):
            try:
                build_fmu(source, folder / file, fmi_version=version)
            except FMUBuildError as exc:
                raise UserError(f"the controller FMU (FMI {version}.0) did not build: {exc}") from None
            built[f"fmi{version}"] = file
    return built


def _replace(tmp: Path, out: Path) -> None:
    """Rename the finished export into place; an earlier export there goes only after."""
    if not out.exists():
        os.rename(tmp, out)
        return
    old = out.with_name(f".{out.name}.{os.getpid()}.old")
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except OSError:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
