#!/usr/bin/env python3
"""Regenerate docs/reproduction.md and docs/figures/: every number of the paper's section 3
beside ours, with the commands, seeds and devices used; and README.md's results section.

    python experiments/make_report.py --in-place --reuse   # from the committed files alone
    python experiments/make_report.py --out-dir runs/report --evolved runs/aibo_walk/best.json
    python experiments/make_report.py --readme-only    # README.md's results table only

README.md's results section (between ``<!-- results:begin -->`` and ``<!-- results:end -->``)
is ``neuroevo.run.report.readme_results()``: one row per result controller in
experiments/results/ with its speed-protocol result, worst case, seed, machine, code
version and command.

Runs neuroevo.analysis.analyze on both controllers (figures -> docs/figures/evolved/ and
docs/figures/tuned/, results -> experiments/results/analysis_{evolved,tuned}.json).
``--reuse`` skips the analysis of a controller whose analysis JSON already exists for
the same file content (sha256). If the evolved controller does not exist yet, the seed
controller (modules.seed_leg_genome / coordination_genome, the start of evolution) stands
in for it and the report says so.
"""
import argparse
import datetime
import hashlib
import json
import platform
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from neuroevo import analysis  # noqa: E402
from neuroevo.core.export import load_controller, save_controller  # noqa: E402
from neuroevo.core.files import atomic_write_text, repo_relative  # noqa: E402
from neuroevo.run import report  # noqa: E402

P = analysis.PAPER


def seed_controller(path: Path) -> Path:
    from neuroevo.simulation import modules

    d = modules.seed_controller(metadata={"origin": "seed controller (start of "
                                                    "evolution), 2.2 Hz CPG"})
    return save_controller(d, path)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def run_analysis(ctrl_path: Path, fig_dir: Path, json_path: Path, args, log) -> dict:
    digest = sha256(ctrl_path)
    if args.reuse and json_path.is_file():
        old = json.loads(json_path.read_text())
        if old.get("controller_sha256") == digest and old.get("budget") == budget(args):
            log(f"[report] reusing {json_path}")
            return old
    from neuroevo.analysis import plots

    with plots.labelled(f"controller {rel(ctrl_path)}, seed {args.seed}"):
        res = analysis.analyze(ctrl_path, fig_dir, trials=args.trials,
                               sweep_trials=args.sweep_trials,
                               posture_trials=args.posture_trials, seed=args.seed, log=log)
    res = _relative_paths(res)     # figure paths as the checkout names them
    res["controller_sha256"] = digest
    res["controller_path"] = rel(ctrl_path)
    res["budget"] = budget(args)
    atomic_write_text(json_path, json.dumps(res, indent=1) + "\n")
    return res


def _relative_paths(x):
    """``x`` with every string that is a path inside the repository made repo-relative."""
    if isinstance(x, dict):
        return {k: _relative_paths(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_relative_paths(v) for v in x]
    if isinstance(x, str) and x.startswith(str(REPO) + "/"):
        return rel(x)
    return x


def budget(args) -> dict:
    return {"trials": args.trials, "sweep_trials": args.sweep_trials,
            "posture_trials": args.posture_trials, "seed": args.seed}


def rel(p) -> str:
    return repo_relative(p)


def f(x, fmt="{:.2f}", none="n/a"):
    return none if x is None else fmt.format(x)


def speed_cell(s):
    return (f"{s['mean_speed_cm_s']:.2f} ± {s['std_speed_cm_s']:.2f} cm/s "
            f"({s['n_success']}/{s['n_trials']} ok)")


def duty_cell(a):
    d = a.get("duty_factor") or {}
    if d.get("duty_factor") is None:
        return "n/a"
    legs = ", ".join(f"{k} {v['mean']:.2f}" for k, v in d["per_leg"].items()
                     if v["mean"] is not None)
    return f"{d['duty_factor']:.2f} ± {d['duty_factor_std']:.2f} ({legs})"


def lesion_cell(a):
    le = a.get("lesions") or {}
    g = le.get("hind_M2_gain_pct")
    h = (le.get("lesions") or {}).get("hind_M2")
    if h is None:
        return "n/a"
    return (f"{f(g, '{:+.1f} %')} (intact {le['baseline']['mean_speed_cm_s']:.2f}, "
            f"lesioned {h['mean_speed_cm_s']:.2f} cm/s)")


def freq_cell(a):
    fr = a.get("frequency")
    if not fr:
        return "n/a"
    return (f"best {fr['best_freq_hz']:.1f} Hz ({fr['best_speed_cm_s']:.2f} cm/s); "
            f"1.8 Hz: {f(fr.get('speed_1.8_cm_s'))}, 2.2 Hz: {f(fr.get('speed_2.2_cm_s'))} "
            f"cm/s; own {f(fr.get('controller_freq_hz'))} Hz")


def sensor_cell(a):
    i = a.get("inputs")
    if not i:
        return "n/a"
    m = ", ".join(i["matters"]) or "none"
    return f"{i['n_matter']} of {len(i['connected'])} connected ({m})"


def fb_cell(a):
    w = list((a.get("feedback_weights") or {}).values())
    if not w:
        return "n/a"
    return f"[{min(w):+.3f}, {max(w):+.3f}]"


def straight_cell(a):
    h = a.get("heading") or {}
    s = a["speed"]
    return (f"{f(s.get('lateral_drift_cm_per_m'), '{:.1f}')} cm/m lateral, "
            f"{f(h.get('heading_drift_deg_per_m'), '{:+.1f}')} deg/m heading")


def device_info() -> str:
    import jax
    import mujoco
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os
    return (f"{cpu} x{os.cpu_count()} ({platform.system()} {platform.release()}), "
            f"python {platform.python_version()}, jax {jax.__version__} "
            f"({jax.default_backend()}), mujoco {mujoco.__version__}")


def _relpath(p: Path, start: Path) -> str:
    import os
    return os.path.relpath(Path(p).resolve(), Path(start).resolve())


def build_markdown(ev, tu, hist, info, args, md_path: Path) -> str:
    md_dir = md_path.parent
    L = []
    L.append("# Reproduction of the paper's results (section 3)\n")
    L.append(f"Generated by `experiments/make_report.py` on {info['date']} — do not edit by "
             "hand; rerun the command below.\n")
    if info["evolved_placeholder"]:
        L.append(f"> **Placeholder:** `{info['evolved_requested']}` does not exist yet, so "
                 "the *seed controller* (the start of evolution) stands in for the evolved "
                 "controller. Rerun this command once the evolution run has written it.\n")
    L.append("All our speeds are the project's speed protocol "
             "(`neuroevo.simulation.evaluate.speed_protocol`: C MuJoCo, flat scene, 3 s flying start, "
             "time for 1 m along the run-up heading, 10 trials with U(±0.05) rad joint "
             "noise, mean over successful trials). The paper's tuned speeds were measured "
             "on the real robot; ours are in simulation.\n")
    L.append("## Paper vs ours\n")
    L.append("| quantity | paper | ours: evolved | ours: tuned |")
    L.append("|---|---|---|---|")
    L.append(f"| speed after evolution (simulation) | {P['speed_after_evolution_cm_s']} cm/s "
             f"| {speed_cell(ev['speed'])} | |")
    L.append(f"| speed after tuning, mean | {P['speed_after_tuning_cm_s']} cm/s (robot) | "
             f"| {speed_cell(tu['speed']) if tu else 'n/a'} |")
    L.append(f"| speed after tuning, top | {P['top_speed_after_tuning_cm_s']} cm/s (robot) "
             f"| {ev['speed']['top_speed_cm_s']:.2f} cm/s | "
             f"{f(tu['speed']['top_speed_cm_s']) + ' cm/s' if tu else 'n/a'} |")
    L.append(f"| duty factor β | {P['duty_factor']} ± {P['duty_factor_std']} (all legs) | "
             f"{duty_cell(ev)} | {duty_cell(tu) if tu else 'n/a'} |")
    L.append(f"| hind-leg M2 (sideways) lesion: speed it adds | +{P['hind_M2_gain_pct']} % | "
             f"{lesion_cell(ev)} | {lesion_cell(tu) if tu else 'n/a'} |")
    L.append(f"| best CPG frequency | {P['best_freq_hz']} Hz (initial {P['initial_freq_hz']}"
             f" Hz) | {freq_cell(ev)} | {freq_cell(tu) if tu else 'n/a'} |")
    L.append(f"| sensors that matter (input lesions, ≥ 5 % or extra failures) | "
             f"{P['sensors_used']} (a hind-leg sensor) | {sensor_cell(ev)} | "
             f"{sensor_cell(tu) if tu else 'n/a'} |")
    L.append(f"| connector → CPG feedback weights | within [-0.08, 0.08] | {fb_cell(ev)} | "
             f"{fb_cell(tu) if tu else 'n/a'} |")
    L.append(f"| straight walking | adjusted by hand | {straight_cell(ev)} | "
             f"{straight_cell(tu) if tu else 'n/a'} |")
    L.append(f"| falls in the speed protocol | — | {ev['speed']['falls']}/"
             f"{ev['speed']['n_trials']} | "
             f"{str(tu['speed']['falls']) + '/' + str(tu['speed']['n_trials']) if tu else 'n/a'} |")
    L.append("")
    if tu:
        s = tu["speed"]
        ok_speed = s["mean_speed_cm_s"] >= P["top_speed_after_tuning_cm_s"]
        drift = s.get("lateral_drift_cm_per_m")
        ok_drift = drift is not None and drift < 10.0
        ok_falls = s["falls"] == 0 and s["n_success"] == s["n_trials"]
        L.append("**Target** (tuned controller: ≥ 47.34 cm/s by the speed protocol, "
                 "< 10 cm/m lateral drift, no falls in 10 trials): "
                 f"speed {'met' if ok_speed else 'NOT met'} ({s['mean_speed_cm_s']:.2f}), "
                 f"drift {'met' if ok_drift else 'NOT met'} ({f(drift, '{:.1f}')}), "
                 f"falls {'met' if ok_falls else 'NOT met'} ({s['falls']}).\n")
    L.append("Definitions: duty factor = ground-contact ticks / stride ticks per leg and "
             "stride (strides = CPG periods), mean ± std over all strides of all legs. "
             "Lesion = output neuron without incoming synapses and bias 0, i.e. its set "
             "point stays at the home angle; 'speed it adds' = v_intact / v_lesioned − 1. "
             "Input lesion = the input neuron's outgoing synapses removed. Frequency sweep "
             "= the CPG ring rebuilt with `cpg.ring_weights` (biases and feedback kept).\n")
    if hist:
        c = hist["config"]
        L.append("## Tuning (OpenAI-ES + Adam)\n")
        meta = tu["controller"].get("metadata") or {}
        stages = list(meta.get("tuning_stages", [])) + [meta.get("tuned", {})]
        if len(stages) > 1:
            L.append(f"The tuned controller was made in {len(stages)} stages:\n")
            L.append("| stage | from | speed before → after (cm/s) | CPG (Hz) | iterations × "
                     "samples | wall (s) | command |")
            L.append("|---|---|---|---|---|---|---|")
            for k, st in enumerate(stages, 1):
                L.append(f"| {k} | `{st.get('from')}` | {f(st.get('speed_before_cm_s'))} → "
                         f"{f(st.get('speed_after_cm_s'))} | {f(st.get('freq_hz_before'))} → "
                         f"{f(st.get('freq_hz'))} | {st.get('iterations')} × "
                         f"{st.get('pop_size')} | {f(st.get('wall_s'), '{:.0f}')} | "
                         f"`{st.get('command', '')}` |")
            L.append("\nThe last stage in detail:\n")
        L.append(f"Tuned from `{hist.get('source') or stages[-1].get('from')}`.")
        sb, sa = hist.get("speed_before"), hist.get("speed_after")
        if sb and sa:
            L.append(f"Speed protocol before tuning {sb['mean_speed_cm_s']:.2f} cm/s, after "
                     f"{sa['mean_speed_cm_s']:.2f} cm/s (top {sa['top_speed_cm_s']:.2f}).")
        L.append(f"CPG frequency {f(hist.get('freq_hz_before'))} → "
                 f"{f(hist.get('freq_hz_after'))} Hz. {c['iterations']} iterations × "
                 f"{c['pop_size']} samples (+ centre), σ = {c['sigma']}, Adam lr = {c['lr']}, "
                 f"seed {c['seed']}, {c['episode_s']} s episodes with {c['runup_s']} s "
                 f"run-up, groups {', '.join(c['groups'])}, tie {c['tie']}, drift weight "
                 f"{c['drift_weight']}; {hist['wall_s']:.0f} s wall on {c['device']}.\n")
        before, after = hist.get("params_before", {}), hist.get("params", {})
        ch = sorted(((k, before.get(k), v) for k, v in after.items()),
                    key=lambda t: -abs((t[2] or 0) - (t[1] or 0)))[:12]
        if ch:
            L.append("Largest parameter changes:\n")
            L.append("| parameter | before | after |")
            L.append("|---|---|---|")
            for k, b, a in ch:
                L.append(f"| `{k}` | {f(b, '{:.4f}')} | {f(a, '{:.4f}')} |")
            L.append("")
        if info.get("history_png"):
            L.append(f"![tuning history]({_relpath(info['history_png'], md_dir)})\n")
    L.append("## Figures\n")
    for label, a in (("evolved", ev), ("tuned", tu)):
        if not a:
            continue
        L.append(f"### {label}\n")
        for name, p in (a.get("figures") or {}).items():
            p = REPO / p           # repo-relative in a written analysis; absolute stays
            if p.is_file():
                L.append(f"![{label} {name}]({_relpath(p, md_dir)})")
        L.append("")
    L.append("## How this was made\n")
    L.append(f"* Report: `{info['command']}`")
    L.append(f"* Evolved controller: `{info['evolved']}` (sha256 {info['evolved_sha'][:12]}); "
             f"metadata: `{json.dumps(ev['controller'].get('metadata', {}))[:300]}`")
    if tu:
        tm = (tu["controller"].get("metadata") or {}).get("tuned", {})
        L.append(f"* Tuned controller: `{info['tuned']}` (sha256 {info['tuned_sha'][:12]}); "
                 f"made by `{tm.get('command', 'experiments/tune.py (command not recorded)')}`"
                 f", seed {tm.get('seed')}, backend {tm.get('backend')}, device: "
                 f"{tm.get('device')}")
    L.append(f"* Analysis: `neuroevo.analysis.analyze`, {args.trials} speed-protocol trials "
             f"per baseline / lesion, {args.sweep_trials} per frequency point, "
             f"{args.posture_trials} per posture point, seed {args.seed}; results in "
             f"`{info['ev_json']}`" + (f" and `{info['tu_json']}`" if tu else "") + ".")
    a_wall = sum(float(a.get("wall_s") or 0.0) for a in (ev, tu) if a)
    L.append(f"* Analyses: {a_wall:.0f} s wall (their own, recorded in their JSON); this "
             f"report generated on {info['device']}.")
    L.append("")
    return "\n".join(L) + "\n"


def build_parser() -> argparse.ArgumentParser:
    """The maintainer's tool: its defaults are the checkout's committed report and results
    (it regenerates them)."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--evolved", type=Path,
                   default=Path("experiments/results/ers7_cpu.json"),
                   help="evolved controller of the report (default: %(default)s)")
    p.add_argument("--tuned", type=Path, default=Path("experiments/results/ers7_tuned.json"),
                   help="tuned controller of the report (default: %(default)s)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--in-place", action="store_true",
                       help="regenerate the checkout's report: docs/reproduction.md, "
                            "docs/figures/, experiments/results/analysis_{evolved,tuned}.json "
                            "and README.md's results section")
    where.add_argument("--out-dir", type=Path, default=None,
                       help="write the report elsewhere: DIR/reproduction.md, DIR/figures/ "
                            "and DIR/analysis_{evolved,tuned}.json (README.md untouched)")
    p.add_argument("--trials", type=int, default=10,
                   help="speed-protocol trials of the baseline and lesions (default 10)")
    p.add_argument("--sweep-trials", type=int, default=10,
                   help="trials per CPG frequency point (default 10)")
    p.add_argument("--posture-trials", type=int, default=5,
                   help="trials per posture point (default 5)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the speed protocol's joint noise (default 0)")
    p.add_argument("--reuse", action="store_true",
                   help="reuse analysis JSON of unchanged controllers")
    p.add_argument("--readme", type=Path, default=REPO / "README.md",
                   help="README whose results section is regenerated (default: the "
                        "checkout's)")
    p.add_argument("--readme-only", action="store_true",
                   help="only regenerate README.md's results section (no analysis)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv=None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if not (args.readme_only or args.in_place or args.out_dir):
        p.error("say where the report goes: --in-place (the checkout's docs/ and "
                "experiments/results/) or --out-dir DIR")
    if args.in_place:
        args.out, args.figures = REPO / "docs" / "reproduction.md", REPO / "docs" / "figures"
        args.results = REPO / "experiments" / "results"
    elif args.out_dir:
        args.out, args.figures = args.out_dir / "reproduction.md", args.out_dir / "figures"
        args.results = args.out_dir
    log = (lambda *a, **k: None) if args.quiet else print
    if args.readme_only:
        changed = report.update_readme(args.readme)
        log(f"{'updated' if changed else 'unchanged'}: {rel(args.readme)} results section")
        return 0
    t0 = time.perf_counter()
    info = {"date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
            "command": " ".join(["python", "experiments/make_report.py"] + [
                repo_relative(a) if Path(a).is_absolute() else a
                for a in (argv if argv is not None else sys.argv[1:])]),
            "device": device_info(), "evolved_requested": rel(args.evolved)}
    ev_path = args.evolved
    info["evolved_placeholder"] = not ev_path.is_file()
    if info["evolved_placeholder"]:
        ev_path = args.results / "seed_controller.json"
        if not ev_path.is_file():
            seed_controller(ev_path)
        log(f"[report] {args.evolved} not found: using the seed controller {ev_path}")
    info["evolved"], info["evolved_sha"] = rel(ev_path), sha256(ev_path)
    load_controller(ev_path)
    ev_json = args.results / "analysis_evolved.json"
    info["ev_json"] = rel(ev_json)
    ev = run_analysis(ev_path, args.figures / "evolved", ev_json, args, log)
    tu = hist = None
    if args.tuned.is_file():
        info["tuned"], info["tuned_sha"] = rel(args.tuned), sha256(args.tuned)
        tu_json = args.results / "analysis_tuned.json"
        info["tu_json"] = rel(tu_json)
        tu = run_analysis(args.tuned, args.figures / "tuned", tu_json, args, log)
        hp = args.tuned.with_suffix(".history.json")
        if hp.is_file():
            hist = json.loads(hp.read_text())
        png = args.tuned.with_suffix(".history.png")
        if png.is_file():
            dst = args.figures / "tuning_history.png"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(png, dst)
            info["history_png"] = dst
    else:
        log(f"[report] {args.tuned} not found: no tuned column")
    info["wall_s"] = time.perf_counter() - t0
    md = build_markdown(ev, tu, hist, info, args, args.out)
    atomic_write_text(args.out, md)
    log(f"wrote {args.out} ({info['wall_s']:.0f} s)")
    if args.in_place:
        changed = report.update_readme(args.readme)
        log(f"{'updated' if changed else 'unchanged'}: {rel(args.readme)} results section")
    return 0


if __name__ == "__main__":
    sys.exit(main())
