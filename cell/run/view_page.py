"""The live view's page (cell/run/view.py serves it): one HTML file, no external resource, plain
canvas plots, fed by the /events stream; it repaints (plots and frame) at most every PAINT_MS. A
scrubber under the frame shows any iteration so far (frame, state, a marker on the plots); at its
right end it follows the run. Once the run has ended the page shows its outcome and summary."""

PAGE = r"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>cell servo: live view</title>
<style>
:root{--bg:#f4f5f7;--card:#fff;--ink:#1d2430;--mute:#667085;--line:#e3e6eb;--accent:#1f77b4}
*{box-sizing:border-box}body{margin:0;font:14px/1.4 system-ui,-apple-system,"Segoe UI",sans-serif;
background:var(--bg);color:var(--ink)}
header{display:flex;align-items:center;gap:1rem;padding:.7rem 1.2rem;background:#1d2430;color:#fff}
header h1{font-size:1.05rem;margin:0;font-weight:600}header .run{color:#c9d1dc;font-family:monospace}
#badge{padding:.15rem .6rem;border-radius:1rem;background:#667085;font-weight:600;text-transform:uppercase;
font-size:.75rem;letter-spacing:.04em}
#badge.tracking,#badge.holding{background:#1f77b4}#badge.converged{background:#2ca02c}
#badge.interrupted,#badge.stopping{background:#ff7f0e}#badge.failed{background:#d62728}
#stop{margin-left:auto;background:#d62728;color:#fff;border:0;border-radius:.4rem;padding:.55rem 1.3rem;
font-size:1rem;font-weight:700;cursor:pointer}#stop:disabled{background:#999;cursor:default}
main{display:grid;grid-template-columns:minmax(0,3fr) minmax(17rem,2fr);gap:1rem;padding:1rem 1.2rem;align-items:start}
.card{background:var(--card);border:1px solid var(--line);border-radius:.5rem;padding:.8rem}
.card h2{font-size:.8rem;text-transform:uppercase;letter-spacing:.05em;color:var(--mute);margin:0 0 .5rem}
#frame{width:100%;display:block;border-radius:.3rem;background:#ddd;aspect-ratio:16/9}
table{border-collapse:collapse;width:100%}td{padding:.18rem .3rem;border-bottom:1px solid var(--line)}
td:first-child{color:var(--mute)}td:last-child{text-align:right;font-family:monospace}
canvas{width:100%;height:190px;display:block}.side{display:grid;gap:1rem;align-content:start}
#outcome{font-weight:600}.legend{font-size:.75rem;color:var(--mute)}
.scrub{display:flex;gap:.6rem;align-items:center;margin:.4rem 0}.scrub input{flex:1}
#summary td:last-child{text-align:left;font-family:inherit}
@media (max-width:900px){main{grid-template-columns:1fr}}
</style></head><body>
<header><h1>cell servo &middot; live view</h1><span class="run" id="run">waiting for the run</span>
<span id="badge">connecting</span><button id="stop" title="Stop the run as Ctrl-C does">Stop</button></header>
<main>
<div class="card"><h2>camera</h2><img id="frame" alt="latest frame">
<div class="scrub"><input id="scrub" type="range" min="0" max="0" value="0" aria-label="iteration shown">
<span id="scrubk">-</span></div>
<div class="legend">filled dots: detected corners &middot; squares: desired corners &middot; thin lines:
planned image trajectory &middot; rings: where the plan is now</div></div>
<div class="side">
<div class="card"><h2>state</h2><table>
<tr><td>iteration</td><td id="k">-</td></tr><tr><td>state</td><td id="state">-</td></tr>
<tr><td>|f - fd|</td><td id="err">-</td></tr><tr><td>threshold</td><td id="thr">-</td></tr>
<tr><td>software ms (grab+detect+control+send)</td><td id="sw">-</td></tr>
<tr><td>iteration ms (wall)</td><td id="it">-</td></tr><tr><td>detect / control / send ms</td><td id="st">-</td></tr>
<tr><td>v mm/iter (x y z)</td><td id="v">-</td></tr><tr><td>w deg/iter (x y z)</td><td id="w">-</td></tr>
</table><p id="outcome"></p><table id="summary"></table></div>
<div class="card"><h2>error norm |f - fd| (px, log scale)</h2><canvas id="errplot"></canvas></div>
<div class="card"><h2>twist per iteration (v mm, w deg)</h2><canvas id="twist"></canvas></div>
</div></main>
<script>
const TOKEN = __TOKEN__;
const q = (extra) => { const p = new URLSearchParams(extra || {}); if (TOKEN) p.set("token", TOKEN);
  const s = p.toString(); return s ? "?" + s : ""; };
const $ = (id) => document.getElementById(id);
const recs = []; let info = {}; let want = -1, loading = false, shown = -1;
const C6 = ["#d62728","#2ca02c","#1f77b4","#ff7f0e","#9467bd","#8c564b"];
function fmt(x, n) { return x === null || x === undefined ? "-" : Number(x).toFixed(n); }
let follow = true;  // the scrubber at its right end: the newest iteration is shown
function marker(g, X, H, B) { if (!latest) return; g.strokeStyle = "#98a2b3"; g.setLineDash([2, 3]);
  g.beginPath(); g.moveTo(X(latest.k), 8); g.lineTo(X(latest.k), H - B); g.stroke(); g.setLineDash([]); }
function loadFrame() {
  if (loading || want < 0 || want === shown) return;
  loading = true; const k = want; const img = $("frame");
  img.onload = () => { loading = false; shown = k; img.dataset.k = k; };
  img.onerror = () => { loading = false; setTimeout(loadFrame, 200); };
  img.src = "frame.jpg" + q({k: k});
}
function axes(cv) {
  const r = window.devicePixelRatio || 1, W = cv.clientWidth, H = cv.clientHeight;
  cv.width = W * r; cv.height = H * r; const g = cv.getContext("2d"); g.scale(r, r);
  g.clearRect(0, 0, W, H); g.font = "11px system-ui"; return [g, W, H];
}
function frameBox(g, W, H, L, B, n, yl) {
  g.strokeStyle = "#c5cad3"; g.strokeRect(L, 8, W - L - 8, H - 8 - B);
  g.fillStyle = "#667085"; g.fillText("iteration", W / 2 - 20, H - 4);
  g.fillText("0", L, H - B + 13); g.fillText(String(Math.max(n - 1, 1)), W - 24, H - B + 13);
}
function plotErr() {
  const cv = $("errplot"); const [g, W, H] = axes(cv); const L = 42, B = 28;
  const pts = recs.filter(r => r.e_final_px !== null && r.e_final_px > 0);
  cv.dataset.points = pts.length;
  const thr = info.threshold_px || 1; const n = Math.max(recs.length, 2);
  let lo = Math.log10(Math.min(thr / 2, ...pts.map(r => r.e_final_px)));
  let hi = Math.log10(Math.max(thr * 10, ...pts.map(r => r.e_final_px)));
  lo = Math.floor(lo); hi = Math.ceil(hi);
  const X = k => L + (W - L - 8) * k / (n - 1), Y = v => 8 + (H - 8 - B) * (hi - Math.log10(v)) / (hi - lo);
  g.strokeStyle = "#eef0f3"; g.fillStyle = "#667085";
  for (let d = lo; d <= hi; d++) { g.beginPath(); g.moveTo(L, Y(10 ** d)); g.lineTo(W - 8, Y(10 ** d)); g.stroke();
    g.fillText(d >= 0 ? String(10 ** d) : "1e" + d, 4, Y(10 ** d) + 4); }
  frameBox(g, W, H, L, B, n);
  g.setLineDash([5, 4]); g.strokeStyle = "#d62728"; g.beginPath(); g.moveTo(L, Y(thr)); g.lineTo(W - 8, Y(thr));
  g.stroke(); g.setLineDash([]); g.fillStyle = "#d62728"; g.fillText("threshold " + thr + " px", W - 110, Y(thr) - 4);
  g.strokeStyle = "#1f77b4"; g.lineWidth = 2; g.beginPath();
  pts.forEach((r, i) => { const x = X(r.k), y = Y(r.e_final_px); i ? g.lineTo(x, y) : g.moveTo(x, y); }); g.stroke();
  g.lineWidth = 1; marker(g, X, H, B);
}
function plotTwist() {
  const cv = $("twist"); const [g, W, H] = axes(cv); const L = 42, B = 28; const n = Math.max(recs.length, 2);
  const rows = recs.filter(r => r.V).map(r => [r.k, ...r.V.slice(0, 3).map(x => x * 1000 * (info.dt || 1)),
    ...r.V.slice(3).map(x => x * 180 / Math.PI * (info.dt || 1))]);
  let m = 1e-3; rows.forEach(r => r.slice(1).forEach(v => m = Math.max(m, Math.abs(v))));
  const X = k => L + (W - L - 8) * k / (n - 1), Y = v => 8 + (H - 8 - B) * (m - v) / (2 * m);
  g.strokeStyle = "#eef0f3"; g.beginPath(); g.moveTo(L, Y(0)); g.lineTo(W - 8, Y(0)); g.stroke();
  g.fillStyle = "#667085"; g.fillText(fmt(m, 2), 4, 16); g.fillText(fmt(-m, 2), 4, H - B); g.fillText("0", 4, Y(0) + 4);
  frameBox(g, W, H, L, B, n);
  ["vx","vy","vz","wx","wy","wz"].forEach((name, j) => {
    g.strokeStyle = C6[j]; g.setLineDash(j < 3 ? [] : [4, 3]); g.beginPath();
    rows.forEach((r, i) => { const x = X(r[0]), y = Y(r[j + 1]); i ? g.lineTo(x, y) : g.moveTo(x, y); }); g.stroke();
    g.fillStyle = C6[j]; g.fillText(name, L + 6 + 26 * j, 20); });
  g.setLineDash([]); marker(g, X, H, B);
}
let latest = null, ended = false;
function show(r) { const sc = $("scrub"); sc.max = recs.length - 1;
  if (follow) { sc.value = sc.max; latest = r; want = r.k; } $("scrubk").textContent = scrubText(); schedule(); }
function scrubText() { return latest ? "iteration " + latest.k + " of " + (recs.length - 1) : "-"; }
$("scrub").addEventListener("input", (e) => { const i = Number(e.target.value);
  follow = i >= recs.length - 1; if (recs[i]) { latest = recs[i]; want = recs[i].k; }
  $("scrubk").textContent = scrubText(); schedule(); });
// A summary value the run did not reach reads as what it means, never as a bare null.
function said(v, missing, unit) { return v === null || v === undefined ? missing : v + (unit || ""); }
function summarize(s) { if (!s) return [];
  return [["iterations to converge", said(s.iterations_to_converge, "not converged")],
    ["frames / commands sent", said(s.frames, "-") + " / " + said(s.commands_sent, "-")],
    ["final error", said(s.final_error_px, "- (no detection)", " px")],
    ["software ms (median, p95)", said(s.software_ms_median, "-") + ", " + said(s.software_ms_p95, "-")],
    ["robot time", said(s.duration_s, "- (no command was sent)", " s from the first command to the end")]]
    .concat(s.egm ? [["EGM stream", s.egm.cycles + " cycles answered, " + s.egm.missed + " missed, reference "
      + "period p99 " + said(s.egm.period_p99_ms, "-", " ms")]] : []); }
function paintText(r) {
  $("k").textContent = r.k; $("state").textContent = r.state; $("err").textContent = fmt(r.e_final_px, 2) + " px";
  const ms = r.ms || {}; $("sw").textContent = fmt(ms.software, 2); $("it").textContent = fmt(ms.iteration, 1);
  $("st").textContent = [ms.detect, ms.control, ms.send].map(x => fmt(x, 2)).join(" / ");
  const dt = info.dt || 1;
  $("v").textContent = r.V ? r.V.slice(0, 3).map(x => fmt(x * 1000 * dt, 2)).join(" ") : "-";
  $("w").textContent = r.V ? r.V.slice(3).map(x => fmt(x * 180 / Math.PI * dt, 2)).join(" ") : "-";
  const b = $("badge");
  if (!ended && !b.classList.contains("stopping")) { b.textContent = r.state; b.className = r.state; }
}
function redraw() { plotErr(); plotTwist(); }
// The page repaints at most every PAINT_MS (the loop may run faster): a browser on the cell's own
// PC then takes little of the CPU the loop's vision needs.
const PAINT_MS = 250; let pending = false;
function schedule() { if (pending) return; pending = true;
  setTimeout(() => { pending = false; if (latest) paintText(latest); redraw(); loadFrame(); }, PAINT_MS); }
const es = new EventSource("events" + q());
function setInfo(d) { info = d; $("run").textContent = d.run ? d.run + (d.scenario ? " (" + d.scenario + ")" : "")
  : "waiting for the run"; $("thr").textContent = d.threshold_px ? d.threshold_px + " px" : "-"; }
es.addEventListener("hello", (m) => { const d = JSON.parse(m.data); setInfo(d); recs.length = 0;
  d.history.forEach(r => recs.push(r)); if (recs.length) show(recs[recs.length - 1]); schedule(); });
es.addEventListener("info", (m) => { setInfo(JSON.parse(m.data)); schedule(); });
es.addEventListener("iteration", (m) => { const r = JSON.parse(m.data); recs.push(r); show(r); });
es.addEventListener("end", (m) => { const d = JSON.parse(m.data); es.close(); ended = true; schedule();
  const b = $("badge"); b.textContent = d.reason; b.className = d.reason === "converged" ? "converged" :
    d.reason === "interrupted" ? "interrupted" : "failed";
  $("outcome").textContent = "Run ended: " + d.reason + " (exit " + said(d.exit_code, "-") + "). " + d.message;
  const t = $("summary"); t.textContent = "";
  summarize(d.summary).forEach(([k, v]) => { const row = t.insertRow(); row.insertCell().textContent = k;
    row.insertCell().textContent = v; });
  $("stop").disabled = true; $("stop").title = "the run has ended"; document.body.dataset.ended = d.reason; });
$("stop").addEventListener("click", async () => {
  $("stop").disabled = true; const b = $("badge"); b.textContent = "stopping"; b.className = "stopping";
  const r = await fetch("stop" + q(), {method: "POST"}); document.body.dataset.stop = r.status; });
window.addEventListener("resize", schedule);
</script></body></html>
"""
