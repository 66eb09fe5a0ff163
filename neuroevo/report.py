"""End of a run: export the best controller, measure it, draw the run's figures."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from neuroevo import evaluate, export, plots
from neuroevo.envs import ers7


def export_best(exp, state, run_dir, name="best") -> Path:
    """Write ``<name>.json`` (neuroevo-controller/1) and ``<name>.cpp`` of the best composite."""
    cfg = exp.cfg
    net = exp.best_network(state.best)
    d = export.genome_to_controller(
        net, exp.layout.names, exp.layout.input_index, exp.layout.output_index, exp.io,
        np.asarray(exp.spec.initial_activation), model=f"models/{cfg.eval_scene}",
        metadata={"generation": int(state.best.generation), "fitness": float(state.best.fitness),
                  "seed": cfg.seed, "cpg_freq_hz": cfg.cpg_freq_hz, "scene": cfg.scene,
                  "backend": exp.backend})
    path = export.save_controller(d, Path(run_dir) / f"{name}.json")
    export.save_cpp(export.load_controller(path), Path(run_dir) / f"{name}.cpp")
    return path


def controller_figures(ctrl_path, out_dir, seconds=4.0, prefix="") -> dict:
    """Connector signals (Fig. 2 bottom), RF M1 vs S1 (Fig. 3), gait diagram; C MuJoCo."""
    ctrl = export.load_controller(ctrl_path)
    rec = evaluate.run_controller(ctrl, seconds=seconds, record=True)
    t = rec.t[:-1]
    names = list(ctrl.names)
    conn = [names.index(f"{leg}_C") for leg in ("RH", "RF", "LH", "LF")]
    out = Path(out_dir)
    files = {}
    files["connectors"] = plots.connector_signals(
        t, np.tanh(rec.activation[:, conn]), [f"C{k + 1} ({leg})" for k, leg in
                                              enumerate(("RH", "RF", "LH", "LF"))],
        out / f"{prefix}connectors.png")
    j = ers7.JOINT_NAMES.index("RF_j1")
    files["m1_s1"] = plots.setpoint_vs_sensor(t, rec.ctrl[:, j], rec.sensors[:, j],
                                              out / f"{prefix}rf_m1_s1.png")
    files["gait"] = plots.gait_diagram(t, rec.contact, ers7.LEGS, out / f"{prefix}gait.png")
    return {k: str(v) for k, v in files.items()}


def finish_run(exp, state, run_dir, log=print) -> dict:
    """Export, speed protocol and figures at the end of ``engine.run``."""
    run_dir = Path(run_dir)
    path = export_best(exp, state, run_dir)
    rows = [json.loads(x) for x in (run_dir / "log.jsonl").read_text().splitlines() if x.strip()]
    files = {"controller": str(path), "cpp": str(path.with_suffix(".cpp")),
             "fitness_plot": str(plots.fitness_curve(rows, run_dir / "plots" / "fitness.png"))}
    files |= controller_figures(path, run_dir / "plots")
    log(f"measuring {path} by the C MuJoCo speed protocol ({exp.cfg.speed_trials} trials)...")
    sp = evaluate.speed_protocol(path, trials=exp.cfg.speed_trials, seed=exp.cfg.seed)
    (run_dir / "speed.json").write_text(json.dumps(sp, indent=2, default=float))
    log(evaluate.format_speed_table(sp))
    return {"speed_mean_cm_s": sp["mean_speed_cm_s"], "speed_top_cm_s": sp["top_speed_cm_s"],
            "speed_successes": sp["n_success"], "speed_falls": sp["falls"],
            "lateral_drift_cm_per_m": sp["lateral_drift_cm_per_m"], "files": files}
