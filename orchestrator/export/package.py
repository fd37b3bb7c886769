"""``onoff-cosim export-controller``: the export folder, whose generated files are written
whole or not at all, beside files of the user's that are never touched.

The folder holds the C library of the planned controller (:mod:`.controller`), its
figures and manifest (``export.json``: RAM, ROM, flags, the plan it was made for, and every
file the export wrote with its SHA-256) and, unless left out, the controller FMUs (FMI 3.0
and FMI 2.0, :mod:`.fmu`). The user's firmware may live beside them.

A folder is exported into if it is absent, empty, or an earlier export of this tool (its
``export.json`` carries :data:`KIND`). A re-export replaces only the files the earlier one
wrote: a file it did not write is kept (and said on stderr), a generated file the user
edited since is refused unless ``force``, and a file of the user's that a new generated
file would overwrite is refused the same way. A folder with another tool's ``export.json``
is foreign and refused.

The files are made in a private staging folder inside the export folder, then renamed into
place one by one; ``export.json`` says ``"complete": false`` while that happens (and lists
both versions of each file), so an interrupted export never looks complete and the next
one recognises every file as its own. A staging folder of a killed export is swept by its
lock (:func:`onoff_cosim.plant_fmu.sweep_locked`)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from onoff_cosim.plant_fmu import locked_folder, sweep_locked
from onoff_cosim.plant_fmu.build import BUILD_PREFIX
from onoff_cosim.plant_fmu.files import file_sha256, lock_folder

from ..config.limits import read_bounded
from ..errors import UserError
from ..notes import note
from .controller import (
    MODE_NAMES,
    SOLVE,
    ControllerPlan,
    c_identifier,
    config_header,
    config_sizes,
    copy_fixed_sources,
    example_main,
    measure,
    plan_header,
    plan_source,
)

__all__ = ["KIND", "MANIFEST", "EarlierExport", "TargetSpec", "check_out_dir", "export_controller"]

#: The file that marks a folder as an export (and holds its figures and its file list).
MANIFEST = "export.json"

#: The manifest's ``kind``: what makes an ``export.json`` this tool's; ``format`` its version.
KIND = "onoff-cosim controller export"
FORMAT = 1

#: The staging folder of an export in progress, inside the export folder.
_STAGING_PREFIX = ".onoff-export-staging-"

#: The temporary folders of an export: the controller FMUs' sources, the compile checks.
_WORK_PREFIXES = ("onoff-ctrl-fmu-", "onoff-export-")


@dataclass
class EarlierExport:
    """What an ``--out`` folder holds: the files an earlier export wrote (name -> the SHA-256
    values it may have, two while an export was being written), and the user's entries."""

    out: Path
    generated: dict[str, set[str]] = field(default_factory=dict)
    edited: list[str] = field(default_factory=list)
    users: list[str] = field(default_factory=list)


def check_out_dir(out: str | os.PathLike, *, force: bool = False) -> EarlierExport:
    """The ``--out`` folder the export may write: absent, empty, or an earlier export of this
    tool whose files the user has not edited (or ``force``). Else a :class:`UserError` naming
    the folder and the files, checked before any planning."""
    out = Path(out)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UserError(f"--out {out}: not a folder; name a folder for the export")
    earlier = EarlierExport(out)
    if not out.is_dir():
        return earlier
    entries = sorted(p.name for p in out.iterdir() if _STAGING_PREFIX not in p.name)
    manifest = out / MANIFEST
    if MANIFEST not in entries:
        if entries:
            held = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
            raise UserError(
                f"--out {out}: the folder holds files ({held}) but no {MANIFEST} of an earlier export; "
                "name an empty or new folder"
            )
        return earlier
    earlier.generated = _generated(manifest, out)
    for name in entries:
        if name == MANIFEST:
            continue
        if name not in earlier.generated:
            earlier.users.append(name)
            continue
        path = out / name
        if path.is_symlink() or not path.is_file() or file_sha256(path) not in earlier.generated[name]:
            earlier.edited.append(name)
    if earlier.edited and not force:
        raise UserError(
            f"--out {out}: {', '.join(earlier.edited)} changed since the export wrote "
            f"{'it' if len(earlier.edited) == 1 else 'them'}; a re-export would replace your changes: "
            "copy them elsewhere, or pass --force to replace them"
        )
    return earlier


def _generated(manifest: Path, out: Path) -> dict[str, set[str]]:
    """The files an earlier export's manifest says it wrote, with their SHA-256 values."""
    try:
        if manifest.is_symlink():
            raise ValueError("a symbolic link")
        doc = json.loads(read_bounded(manifest, f"--out {out}: {MANIFEST}", limit=1 << 22))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise UserError(f"--out {out}: its {MANIFEST} cannot be read ({exc}); name an empty or new folder") from None
    if not isinstance(doc, dict) or doc.get("kind") != KIND:
        raise UserError(
            f"--out {out}: its {MANIFEST} is not an onoff-cosim export's (another tool's file?); the folder is "
            "not an earlier export: name an empty or new folder"
        )
    if doc.get("format") != FORMAT:
        raise UserError(
            f"--out {out}: {MANIFEST} of export format {doc.get('format')!r}, this onoff-cosim writes {FORMAT}"
        )
    listed = {}
    for key in ("generated", "writing"):
        part = doc.get(key, {})
        if not isinstance(part, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in part.items()):
            raise UserError(f"--out {out}: {MANIFEST} field {key!r} must map file names to SHA-256 values")
        for name, sha in part.items():
            if name in ("", ".", "..") or "/" in name or name.startswith(_STAGING_PREFIX) or name == MANIFEST:
                raise UserError(f"--out {out}: {MANIFEST} lists {name!r}, not a file name an export writes")
            listed.setdefault(name, set()).add(sha)
    return listed


def export_controller(
    out: str | os.PathLike,
    name: str,
    plan: ControllerPlan,
    *,
    about: dict,
    fmus: bool = True,
    force: bool = False,
    target: TargetSpec | None = None,
) -> dict:
    """Write the export of ``plan`` to ``out`` and return its summary (files, figures); with
    ``target``, its figures on that microcontroller too (:mod:`.target`), the export refused
    (nothing written) if an update overruns its deadline and ``target.allow_overrun`` is not set."""
    out = Path(out)
    check_out_dir(out, force=force)
    plan.check()
    ident = c_identifier(name)
    for prefix in (*_WORK_PREFIXES, BUILD_PREFIX):  # those of exports killed before they ended
        sweep_locked(prefix)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    folder_lock = lock_folder(out, wait=True)  # one export into a folder at a time
    try:
        earlier = check_out_dir(out, force=force)  # again, under the lock
        with locked_folder(_STAGING_PREFIX, out) as tmp:  # sweeps the staging folders of killed exports
            summary = _write(tmp, ident, name, plan, about, fmus, target)
            written = sorted(p.name for p in tmp.iterdir())
            folders = [f for f in written if (out / f).is_dir() and not (out / f).is_symlink()]
            if folders:
                raise UserError(f"--out {out}: {', '.join(folders)}: a folder where the export writes a file; move it")
            clash = [f for f in written if os.path.lexists(out / f) and f not in earlier.generated]
            if clash and not force:
                raise UserError(
                    f"--out {out}: the export would overwrite {', '.join(clash)}, which the earlier export did not "
                    "write: move them, name another folder, or pass --force to replace them"
                )
            digests = {f: file_sha256(tmp / f) for f in written}
            summary["files"] = written + [MANIFEST]
            _commit(out, tmp, earlier, digests, summary)
    except BaseException:
        if made:  # the folder this export made, left empty by the failure
            _remove_if_empty(out)
        raise
    finally:
        os.close(folder_lock)
    if earlier.users:
        note(f"export-controller: kept your files in {out}: {', '.join(earlier.users)}")
    return {**summary, "out": str(out)}


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass  # not empty (a file of the user's, a staging folder another export holds): kept


@dataclass(frozen=True)
class TargetSpec:
    """What ``export-controller --target`` asks of the export (:func:`.target.measure_target`)."""

    name: str = "cortex-m4f"
    clock: float = 80e6
    delay: int = 0  # [sensing] delay: an update's deadline is (1 + delay) Ts
    seeds: int = 1000  # the seeds run on this machine, the worst of them emulated
    allow_overrun: bool = False
    auto_budget: bool = False  # an overrunning solve gets a node budget set from its deadline


#: Re-measurements of a node budget set from the deadline, each shrinking it, before refusing.
BUDGET_ROUNDS = 4


def _target_figures(
    tmp: Path, ident: str, plan: ControllerPlan, spec: TargetSpec, updates: list[dict]
) -> tuple[dict, ControllerPlan]:
    """The export's figures on the target, and its plan: with ``spec.auto_budget``, the
    plan with the node budget that makes its overrunning solves fit (:func:`_auto_budget`).
    A :class:`UserError` naming the ways out if an update overruns its deadline (unless
    ``spec.allow_overrun``)."""
    from .target import overrun_message

    solves = [u["step"] for u in updates if u["mode"] == SOLVE]
    with locked_folder(_WORK_PREFIXES[1]) as work:  # swept if this process is killed
        report = _measure(tmp, ident, plan, spec, work, solves if spec.auto_budget else ())
        if spec.auto_budget and report.get("node_fit"):
            report, plan = _auto_budget(tmp, ident, plan, spec, updates, work, report)
    report["allow_overrun"] = spec.allow_overrun
    if not report["fits"] and not spec.allow_overrun:
        raise UserError(overrun_message(report))
    return report, plan


def _measure(tmp: Path, ident: str, plan: ControllerPlan, spec: TargetSpec, work: Path, fit_steps=()) -> dict:
    from .target import measure_target

    interim = None if plan.interim is None else plan.interim.first_step
    return measure_target(
        tmp, ident, plan.model, plan.measurement_times, plan.update_times, target=spec.name, clock=spec.clock,
        delay=spec.delay, interim_step=interim, host_seeds=spec.seeds, fit_steps=fit_steps, work=work,
    )  # fmt: skip


def _auto_budget(
    tmp: Path, ident: str, plan: ControllerPlan, spec: TargetSpec, updates: list[dict], work: Path, unbounded: dict
) -> tuple[dict, ControllerPlan]:
    """The node budget set from the deadline (issue 32): the solves that overran without one
    (``unbounded``, measured with their cost per node, :func:`.target.node_cost`) get the most
    head nodes the conservative line of each allows in its deadline at 2 cycles an
    instruction (the least of them: one ``ONOFF_NODE_BUDGET`` serves every update); the
    export is rebuilt with it and emulated again; while an update still overruns, the budget
    shrinks in proportion to the overrun of its node-dependent part (at least by one), at
    most :data:`BUDGET_ROUNDS` times, then to 1 if it still overruns. The report then says the budget, its fits,
    and of the runs on this machine how many hit it, the mean tail gap, and the mean cost
    against the unbounded export's on the same seeds. If no budget fits (1 node overruns,
    or the cost per node could not be measured), the unbounded report is returned (refused,
    naming the ways out, unless ``--allow-overrun``)."""
    from dataclasses import replace

    from .target import CPI_BOUND, budget_from_fit

    fits = unbounded["node_fit"]
    rows = {s["step"]: s for s in unbounded["updates"]}
    derived = {k: budget_from_fit(f, rows[int(k)]["deadline_us"], spec.clock) for k, f in fits.items()}
    if any(b is None for b in derived.values()):
        unbounded["node_budget_search"] = {"fits": fits, "budget": None, "reason": "no cost per node measured"}
        return unbounded, plan
    budget, tried = min(derived.values()), []
    report = unbounded
    for round_ in range(BUDGET_ROUNDS + 1):
        if round_ == BUDGET_ROUNDS:
            budget = 1  # the shrinking did not reach a fit: the least budget there is decides
        bounded = replace(plan, node_budget=int(budget))
        (tmp / "onoff_config.h").write_text(config_header(bounded, updates), encoding="utf-8")
        report = _measure(tmp, ident, bounded, spec, work)
        tried.append(int(budget))
        over = [s for s in report["updates"] if not s["fits"]]  # an update the unbounded run never reached too
        if report["fits"] or budget <= 1 or not over:
            break
        shrink = 1.0
        for s in over:
            fit = fits.get(str(s["step"]))
            fixed = 0.0 if fit is None else fit["fixed"]
            allowed = s["deadline_us"] * 1e-6 * spec.clock / CPI_BOUND
            shrink = min(shrink, max(0.0, allowed - fixed) / max(1.0, s["instructions"] - fixed))
        budget = max(1, min(budget - 1, int(budget * shrink)))
    search = {"budget": int(budget), "tried": tried, "fits": fits, "derived": derived}
    if not report["fits"]:
        (tmp / "onoff_config.h").write_text(config_header(plan, updates), encoding="utf-8")
        late = ", ".join(
            f"step {s['step']} {s['instructions']:,} instructions, {s['wcet_us']:,.0f} us"
            for s in report["updates"] + ([report["plain"]] if report["plain"] else [])
            if not s["fits"]
        )
        search["reason"] = f"a budget of {budget} node{'s' if budget > 1 else ''} still overruns: {late}"
        unbounded["node_budget_search"] = search
        return unbounded, plan
    host, free = report["host"], unbounded["host"]
    search |= {
        "host_runs": host["runs"],
        "budget_hit_runs": host["budget_hit_runs"],
        "mean_tail_gap": host["mean_tail_gap"],
        "mean_cost": host["mean_cost"],
        "mean_cost_unbounded": free["mean_cost"],
        "cost_change": (host["mean_cost"] - free["mean_cost"]) / free["mean_cost"] if free["mean_cost"] else 0.0,
        "unbounded_updates": unbounded["updates"],
    }
    report["node_budget_search"] = search
    return report, bounded


def _write(
    tmp: Path, ident: str, name: str, plan: ControllerPlan, about: dict, fmus: bool, target: TargetSpec | None = None
) -> dict:
    """The generated files in ``tmp``; returns the summary the manifest holds."""
    updates = plan.updates()
    times, updates_at = list(plan.measurement_times), list(plan.update_times)
    what = f"The planned ON-OFF controller of {name}: measurements at {times}, updates at {updates_at}"
    copy_fixed_sources(tmp)
    (tmp / "onoff_config.h").write_text(config_header(plan, updates), encoding="utf-8")
    (tmp / f"{ident}_plan.h").write_text(plan_header(ident), encoding="utf-8")
    (tmp / f"{ident}_plan.c").write_text(plan_source(ident, plan, updates, what), encoding="utf-8")
    (tmp / "example_main.c").write_text(example_main(ident), encoding="utf-8")
    figures = measure(tmp, ident, config_sizes(plan, updates), plan.precision)
    identity = plan.identity()
    on_target = None
    if target is not None:  # the plan then has the node budget the target needs (auto_budget)
        on_target, plan = _target_figures(tmp, ident, plan, target, updates)
    built = _build_fmus(tmp, ident, plan, what, identity) if fmus else {}
    summary = {**about, "name": ident, "plan": identity, **figures.to_json(), "fmus": built}
    summary.update(precision=plan.precision, node_budget=int(plan.node_budget), gate=float(plan.gate))
    if on_target is not None:
        summary["target"] = on_target
    summary["modes"] = [{"step": u["step"], "inputs": u["inputs"], "mode": MODE_NAMES[u["mode"]]} for u in updates]
    summary["aims"] = None if plan.aims is None else plan.aims.tolist()  # each update's shift of x_d
    d = plan.interim
    summary["interim"] = None if d is None else {
        "measurement": d.measure_step, "inputs": [d.first_step, d.update_step - 1], "intervals": len(d.choices)
    }  # fmt: skip
    return summary


def _manifest(summary: dict, generated: dict, writing: dict | None = None) -> str:
    head = {"kind": KIND, "format": FORMAT, "complete": writing is None}
    body = {**head, **summary, "generated": generated} | ({"writing": writing} if writing is not None else {})
    return json.dumps(body, indent=2) + "\n"


def _commit(out: Path, tmp: Path, earlier: EarlierExport, digests: dict, summary: dict) -> None:
    """Move the staged files from ``tmp`` into ``out``: first a manifest that is not complete and
    names both versions of each file, then the files, then the earlier export's files this one
    no longer writes (unedited, or ``force``), then the complete manifest."""
    now = {}
    for name in earlier.generated:
        path = out / name
        if path.is_file() and not path.is_symlink():
            now[name] = file_sha256(path)
    staged = tmp / f"{MANIFEST}.new"
    staged.write_text(_manifest(summary, now, digests), encoding="utf-8")
    os.replace(staged, out / MANIFEST)
    for name in digests:
        target = out / name
        os.replace(tmp / name, target)
    for name in now:
        if name not in digests:
            (out / name).unlink(missing_ok=True)
    staged.write_text(_manifest(summary, digests), encoding="utf-8")
    os.replace(staged, out / MANIFEST)


def _build_fmus(folder: Path, ident: str, plan: ControllerPlan, what: str, plan_id: dict) -> dict:
    """The controller FMUs (FMI 3.0, then 2.0) from the export's C files."""
    from onoff_cosim.plant_fmu import FMUBuildError, build_fmu

    from .fmu import write_model_folder

    built = {}
    with locked_folder(_WORK_PREFIXES[0]) as work:  # swept if this process is killed
        source = work / "model"
        identifier = write_model_folder(source, folder, ident, plan.model, what, plan_id, plan.token())
        for version, file in ((3, f"{identifier}.fmu"), (2, f"{identifier}-fmi2.fmu")):
            try:
                build_fmu(source, folder / file, fmi_version=version)
            except FMUBuildError as exc:
                raise UserError(f"the controller FMU (FMI {version}.0) did not build: {exc}") from None
            built[f"fmi{version}"] = file
    return built
