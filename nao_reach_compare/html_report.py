"""``report.html``: the comparison on one self-contained page.

The page holds the table, the plots (the PNGs of :mod:`.report`, inlined as data URIs) and, for
every policy, an animation of its episode on the showcase scenario: the arm's collision capsules
(:func:`nao_reach_env.geometry.capsule_segments` of the recorded joint angles), the boxes, the
torso and the target, in a side view (x-z) and a top view (x-y), drawn on a ``<canvas>`` by a few
lines of inline script. Nothing is loaded from anywhere: no external URL, no file beside it.
"""

from __future__ import annotations

import base64
import html
import json
import math
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from nao_reach_env.geometry import CAPSULE_RADII_M, capsule_segments
from nao_reach_env.robot_spec import TORSO_CENTER_M, TORSO_HALF_EXTENTS_M

__all__ = ["REPORT_HTML", "DEFAULT_CONTROL_DT_S", "animation", "report_html"]

REPORT_HTML = "report.html"
DEFAULT_CONTROL_DT_S = 0.02  # the envs' control step, for results that do not record theirs
_MM = 1e3
_MARGIN_M = 0.02
# (title, horizontal axis, vertical axis) of each panel: indices into (x, y, z).
_VIEWS = (("side view (x-z)", 0, 2), ("top view (x-y)", 0, 1))


def _mm(values: Any) -> list:
    """Metres -> whole millimetres, as nested lists of ints (small in JSON, finer than a pixel)."""
    return np.rint(np.asarray(values, dtype=float) * _MM).astype(int).tolist()


def _outcome(record: dict) -> str:
    if record["success"]:
        return f"success in {record['steps']} steps"
    if record["collision"]:
        pairs = ", ".join(record.get("collision_pairs") or [])
        return f"collision after {record['steps']} steps" + (f" ({pairs})" if pairs else "")
    return f"no success in {record['steps']} steps"


def _boxes_m(record: dict, n_frames: int) -> np.ndarray:
    """The record's boxes as (frames, slots, 6): centre and half extents per slot and step."""
    flat = np.asarray(record.get("boxes_m") or [], dtype=float)
    if flat.size == 0:
        return np.zeros((n_frames, 0, 6))
    return flat.reshape(flat.shape[0], -1, 6)


def animation(record: dict) -> Optional[dict[str, Any]]:
    """What the page's script draws for one recorded episode, in millimetres; None without joint angles.

    ``arm``: per step, the capsules' axis end points (start, end) in the torso frame; ``boxes``:
    per step, the centre and half extents of each box present (one frame when no box moves);
    ``goal``: the target.
    """
    joints = record.get("joint_rad")
    if not joints:
        return None
    start, end = capsule_segments(np.asarray(joints, dtype=float))  # (steps + 1, capsules, 3) each
    arm = np.stack([start, end], axis=2)  # (steps + 1, capsules, 2, 3)
    boxes = _boxes_m(record, len(joints))
    boxes = boxes[:, (boxes[0, :, 3:] > 0).all(axis=1), :]  # empty slots have zero half extents
    if np.abs(boxes - boxes[:1]).max(initial=0.0) <= 1e-9:
        boxes = boxes[:1]
    return {"arm": _mm(arm), "boxes": _mm(boxes), "goal": _mm(record["goal_m"]),
            "steps": int(record["steps"]), "success": bool(record["success"]),
            "collision": bool(record["collision"]), "outcome": _outcome(record)}


def _bounds_m(records: Sequence[dict]) -> list[list[float]]:
    """One (x0, x1, y0, y1) per view around everything drawn in any policy's episode, so that every
    animation has the same scale."""
    torso = np.asarray(TORSO_CENTER_M)
    points = [torso - TORSO_HALF_EXTENTS_M, torso + TORSO_HALF_EXTENTS_M]
    radius = float(CAPSULE_RADII_M.max())
    for r in records:
        start, end = capsule_segments(np.asarray(r["joint_rad"], dtype=float))
        ends = np.concatenate([start, end]).reshape(-1, 3)
        points += [ends.min(axis=0) - radius, ends.max(axis=0) + radius, np.asarray(r["goal_m"], dtype=float)]
        boxes = _boxes_m(r, len(r["joint_rad"])).reshape(-1, 6)
        boxes = boxes[(boxes[:, 3:] > 0).all(axis=1)]
        if boxes.size:
            points += [(boxes[:, :3] - boxes[:, 3:]).min(axis=0), (boxes[:, :3] + boxes[:, 3:]).max(axis=0)]
    lo = np.min(points, axis=0) - _MARGIN_M
    hi = np.max(points, axis=0) + _MARGIN_M
    return [[float(lo[i]), float(hi[i]), float(lo[j]), float(hi[j])] for _, i, j in _VIEWS]


def _showcase(results: dict) -> tuple[list[str], dict[str, Any]]:
    """The policies in order and the animation data of the showcase scenario."""
    seed = results.get("showcase_seed")
    names = [s["name"] for s in results["policies"]]
    recs = {r["policy"]: r for r in results["episodes"] if r["seed"] == seed and r.get("joint_rad")}
    control_dt_s = float(results.get("control_dt_s") or DEFAULT_CONTROL_DT_S)
    data: dict[str, Any] = {
        "dt_ms": control_dt_s * 1e3,
        "views": [title for title, _, _ in _VIEWS],
        "axes": [[i, j] for _, i, j in _VIEWS],
        "radii": _mm(CAPSULE_RADII_M),
        "torso": _mm(list(TORSO_CENTER_M) + list(TORSO_HALF_EXTENTS_M)),
        "bounds": _mm(_bounds_m(list(recs.values()))) if recs else None,
        "policies": {name: animation(recs[name]) for name in names if name in recs},
    }
    return names, data


def _png_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _json_for_script(data: Any) -> str:
    """JSON that is safe inside ``<script>``: no ``</`` and no HTML comment openers."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def _machine_line(run: Mapping[str, Any]) -> str:
    from .readme import machine_description  # readme imports report, which imports this module

    machine = machine_description(run)
    parts = [machine] if machine else []
    backend = run.get("backend")
    if backend:
        workers = run.get("workers")
        plural = "s" if workers != 1 else ""
        parts.append(f"backend {backend}" + (f", {workers} worker{plural}" if workers else ""))
    wall = run.get("wall_time_s")
    if isinstance(wall, (int, float)) and math.isfinite(wall):
        parts.append(f"{wall:.0f} s of episodes")
    return "; ".join(parts)


_STYLE = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222;max-width:1400px}
table{border-collapse:collapse;font-size:13px}th,td{border:1px solid #ccc;padding:3px 6px}
td{text-align:right;white-space:nowrap}td:first-child{text-align:left;font-weight:600}th{background:#f3f3f3}
.plots img{max-width:100%;margin:6px 0;display:block}
.anims{display:flex;flex-wrap:wrap;gap:14px}figure{margin:0;border:1px solid #ddd;padding:6px}
figcaption{font-size:13px}.ok{color:#1a7f37}.bad{color:#b42318}.meh{color:#8a6d00}
.controls{margin:8px 0}.note{color:#666;font-size:13px}
"""

# Draws frame k of every animation: both views side by side, boxes grey, torso light grey, the
# capsules as round-capped strokes (their exact outline when seen along an axis), the hand's trail
# so far in blue and the target as a green ring on top.
_SCRIPT = """
const D=JSON.parse(document.getElementById('anim-data').textContent);
const P=260,GAP=20,TOP=18,slider=document.getElementById('step'),label=document.getElementById('step-label');
const button=document.getElementById('play');let playing=true,k=0;
const last=Math.max(0,...Object.values(D.policies).map(a=>a.arm.length-1));slider.max=last;
function draw(c,a,k){const g=c.getContext('2d');g.clearRect(0,0,c.width,c.height);
 const f=Math.min(k,a.arm.length-1),bx=a.boxes[Math.min(f,a.boxes.length-1)]||[];
 D.axes.forEach(([i,j],v)=>{const [x0,x1,y0,y1]=D.bounds[v],s=Math.min(P/(x1-x0),P/(y1-y0)),ox=v*(P+GAP);
  const X=p=>ox+(p[i]-x0)*s,Y=p=>TOP+P-(p[j]-y0)*s;
  g.fillStyle='#222';g.font='12px sans-serif';g.fillText(D.views[v],ox+4,12);
  g.strokeStyle='#bbb';g.lineWidth=1;g.strokeRect(ox,TOP,P,P);
  const rect=(b,fill)=>{g.fillStyle=fill;const lo=[b[0]-b[3],b[1]-b[4],b[2]-b[5]],hi=[b[0]+b[3],b[1]+b[4],b[2]+b[5]];
   g.fillRect(X(lo),Y(hi),(hi[i]-lo[i])*s,(hi[j]-lo[j])*s);};
  rect(D.torso,'rgba(0,0,0,0.12)');bx.forEach(b=>rect(b,'rgba(110,110,110,0.55)'));
  g.strokeStyle='rgba(31,119,180,0.6)';g.lineWidth=1;g.beginPath();
  for(let t=0;t<=f;t++){const h=a.arm[t][a.arm[t].length-1][1];t?g.lineTo(X(h),Y(h)):g.moveTo(X(h),Y(h));}g.stroke();
  g.lineCap='round';a.arm[f].forEach((seg,n)=>{g.strokeStyle=['#e07b00','#f5a623','#c05000'][n%3];
   g.lineWidth=2*D.radii[n]*s;g.beginPath();g.moveTo(X(seg[0]),Y(seg[0]));g.lineTo(X(seg[1]),Y(seg[1]));g.stroke();});
  g.strokeStyle='#1a7f37';g.lineWidth=2;g.beginPath();g.arc(X(a.goal),Y(a.goal),5,0,2*Math.PI);g.stroke();});
 c.dataset.frame=f;}
function show(){document.querySelectorAll('canvas[data-policy]').forEach(c=>draw(c,D.policies[c.dataset.policy],k));
 slider.value=k;label.textContent='step '+k+' of '+last;}
slider.oninput=()=>{k=+slider.value;playing=false;button.textContent='play';show();};
button.onclick=()=>{playing=!playing;button.textContent=playing?'pause':'play';};
let hold=0;setInterval(()=>{if(!playing)return;if(k>=last){if(++hold<50)return;hold=0;k=0;}else k++;show();},D.dt_ms);
show();
"""


def report_html(results: dict, comparison: dict, plots: Mapping[str, bytes],
                table: tuple[Sequence[str], Sequence[Sequence[str]]]) -> str:
    """The page: ``table`` (header, rows) first, then ``plots`` (title -> PNG bytes), then one
    animation per policy of its showcase episode (a note instead where none was recorded)."""
    esc = html.escape
    names, data = _showcase(results)
    header, rows = table
    seeds = comparison["seeds"]
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           f"<title>NaoReach comparison: {esc(comparison['env_id'])}, {comparison['episodes']} "
           "scenarios</title>",
           f"<style>{_STYLE}</style></head><body>",
           f"<h1>Comparison on {esc(comparison['env_id'])}, {comparison['episodes']} scenarios</h1>",
           f"<p>Scenario seeds {seeds[0]}-{seeds[-1]} (the "
           f"<code>{esc(str(comparison.get('seed_range')))}</code> "
           "range), the same for every policy. In brackets: 95 % intervals (Wilson for rates, bootstrap "
           "for means).</p>"]
    run = comparison.get("run") or {}
    if run.get("command"):
        out.append(f"<p class=\"note\">Command: <code>{esc(str(run['command']))}</code></p>")
    machine = _machine_line(run)
    if machine:
        out.append(f"<p class=\"note\">Run on: {esc(machine)}</p>")
    out.append('<table id="results"><thead><tr>' + "".join(f"<th>{esc(h)}</th>" for h in header)
               + "</tr></thead><tbody>")
    out += ["<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>" for row in rows]
    out.append("</tbody></table>")
    out.append(f"<h2>Showcase: scenario seed {esc(str(results.get('showcase_seed')))}</h2>")
    out.append('<p class="note">Each policy\'s episode on the same scenario, from the recorded joint '
               "angles: the arm's collision capsules (orange), the boxes (grey), the torso (light grey), "
               "the target (green ring) and the hand's path so far (blue). Real time.</p>")
    if data["policies"]:
        out.append('<div class="controls"><button id="play">pause</button> '
                   '<input id="step" type="range" min="0" max="0" value="0"> '
                   '<span id="step-label"></span></div>')
    out.append('<div class="anims">')
    width, height = 2 * 260 + 20, 260 + 18 + 2
    for name in names:
        a = data["policies"].get(name)
        out.append("<figure>")
        if a is None:
            out.append(f'<p class="note" data-missing="{esc(name)}">no recorded joint angles for '
                       f"{esc(name)} on this scenario</p>")
        else:
            css = "ok" if a["success"] else ("bad" if a["collision"] else "meh")
            out.append(f'<canvas data-policy="{esc(name)}" width="{width}" height="{height}" '
                       f'aria-label="{esc(name)}: {esc(a["outcome"])}"></canvas>')
            out.append(f'<figcaption><b>{esc(name)}</b>: <span class="{css}">{esc(a["outcome"])}</span>'
                       "</figcaption>")
        out.append("</figure>")
    out.append("</div>")
    out.append('<h2>Plots</h2><div class="plots">')
    for title, png in plots.items():
        out.append(f'<img alt="{esc(title)}" title="{esc(title)}" src="{_png_uri(png)}">')
    out.append("</div>")
    if data["policies"]:
        out.append(f'<script type="application/json" id="anim-data">{_json_for_script(data)}</script>')
        out.append(f"<script>{_SCRIPT}</script>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
