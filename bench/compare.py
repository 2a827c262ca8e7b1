"""Ratios of odip's bench figures against MuJoCo's, from one compare.sh run."""
import json
import statistics
import sys
from pathlib import Path

out = Path(sys.argv[1])
ours = [json.loads((out / f).read_text()) for f in ("odip.json", "odip2.json") if (out / f).exists()]
o = {k: statistics.median(r[k] for r in ours) for k in ours[0] if isinstance(ours[0][k], (int, float))}
o.update({k: ours[0][k] for k in ours[0] if isinstance(ours[0][k], str)})
o["dense_ycb2d_images_per_s_all_threads"] = ours[0]["dense_ycb2d_images_per_s_all_threads"]
mjp = json.loads((out / "mj_physics.json").read_text())["results"]["mj"]
mjr = json.loads((out / "mj_render.json").read_text())["results"]
mje = json.loads((out / "mj_env.json").read_text())["single"]
med = lambda rows, k: statistics.median(r[k] for r in rows)
mj_settle, mj_us = med(mjp, "settle_wall_s"), med(mjp, "us_run")
mj_render = mjr["mj egl noshad lowlevel rgb+d+seg  640x480"]["median"] * 1e3
mj_env = 5 / (mje["reset"]["median"] + 5 * mje["step"]["median"])
rows = [
    ("pick env, env-steps/s incl. resets", o["pick_env_steps_per_s"], mj_env, "higher", 1.5),
    ("pile drop+settle wall s", o["settle_wall_s_median"], mj_settle, "lower", 1.0),
    ("physics us/step while settling", o["settle_us_per_step"], mj_us, "info", None),
    ("640x480 RGB+depth+mask ms (mj: one pass rgb+d+seg)", o["render_640x480_ms_median"], mj_render, "lower", 0.5),
]
print(f"adapter: {o['adapter']}; odip physics dt {o['physics_dt']:.5f} s, MuJoCo dt {mjp[0]['dt']} s")
print(f"{'figure':52s} {'odip':>9s} {'MuJoCo':>9s} {'ratio':>7s}  target")
for name, a, b, better, target in rows:
    ratio = a / b if better != "lower" else a / b
    tgt = "" if target is None else (f">= {target}x MuJoCo" if better == "higher" else f"<= {target}x MuJoCo")
    print(f"{name:52s} {a:9.3f} {b:9.3f} {ratio:7.2f}  {tgt}")
one = json.loads((out / "odip_1core.json").read_text()) if (out / "odip_1core.json").exists() else None
print(f"GOR steps/s (256x256, 5 views, top-down policy): {o['gor_steps_per_s']:.1f} on 2 cores" + (f", {one['gor_steps_per_s']:.1f} on one core (taskset, LP_NUM_THREADS=1)" if one else "") + " (target >= 8 on one core)")
print(f"dense-ycb2d images/s: {o['dense_ycb2d_images_per_s_1_thread']:.1f} on 1 thread, {o['dense_ycb2d_images_per_s_all_threads']:.1f} on {o['threads']} (target >= 10)")
gym_path = out / "odip_gym.json"
if gym_path.exists():
    g = json.loads(gym_path.read_text())
    v = g["vector"]
    print(f"Python env (a GOR per step), env-steps/s incl. resets: {g['single']['steps_per_s']:.2f} = {g['single']['steps_per_s'] / mj_env:.2f}x MuJoCo's pick env (target >= 1.5x)")
    print(f"native vector env: 2 cells {v['native2']['median']:.2f} vs 1 cell {v['native1']['median']:.2f} = {v['native2']['median'] / v['native1']['median']:.2f}x (target >= 1.7x); AsyncVectorEnv(2) {v['async2']['median']:.2f}")
print(f"one cell resident: {o['cell_rss_mb']:.0f} MB (target < 200)")
(out / "summary.json").write_text(json.dumps(dict(odip=o, mujoco=dict(env_steps_per_s=mj_env, settle_wall_s=mj_settle, us_per_step=mj_us, render_640x480_rgbd_seg_ms=mj_render)), indent=1))
