// Training curves (GET /v1/jobs/{id}/curves, GET /v1/models/{id}/curves): a chart per stage of its losses
// over its steps, on a log scale so that losses of different sizes read side by side; each loss's last
// value in the legend. The learning rate and the gradient norm are left out: they are no losses.
import { api, el, svg } from "/web/app.js";

const COLORS = ["#2563eb", "#f59e0b", "#10b981", "#ef4444", "#8b5cf6", "#0891b2", "#db2777", "#65a30d"];
const NOT_LOSSES = new Set(["lr", "grad_norm"]);
const W = 380, H = 170, LEFT = 46, RIGHT = 10, TOP = 8, BOTTOM = 22;

const short = (v) => (v >= 100 ? v.toFixed(0) : String(Number(v.toPrecision(2))));

// The y ticks of a log axis from `lo` to `hi` (log10): its two ends and the powers of ten between them that
// are not crowding an end.
function ticks(lo, hi) {
  const marks = [lo, hi];
  for (let p = Math.ceil(lo); p <= Math.floor(hi); p += 1) if (p - lo > 0.2 && hi - p > 0.2) marks.push(p);
  return [...new Set(marks)].map((m) => 10 ** m);
}

// One line per series; a point without a positive value (a NaN loss, a zero) breaks the line there.
function line(steps, values, x, y) {
  let path = "";
  let pen = "M";
  values.forEach((v, i) => {
    if (!(v > 0)) { pen = "M"; return; }
    path += `${pen}${x(steps[i]).toFixed(1)},${y(v).toFixed(1)} `;
    pen = "L";
  });
  return path.trim();
}

function stageChart({ stage, steps, series }) {
  const names = Object.keys(series).filter((n) => !NOT_LOSSES.has(n) && series[n].some((v) => v > 0));
  if (!names.length || !steps.length) return null;
  const values = names.flatMap((n) => series[n].filter((v) => v > 0));
  const lo = Math.log10(Math.min(...values)), hi = Math.log10(Math.max(...values));
  const span = hi - lo || 1;
  const first = steps[0], last = steps[steps.length - 1];
  const x = (s) => LEFT + (W - LEFT - RIGHT) * (last > first ? (s - first) / (last - first) : 0.5);
  const y = (v) => TOP + (H - TOP - BOTTOM) * (hi - Math.log10(v)) / span;
  const root = svg("svg", { viewBox: `0 0 ${W} ${H}`, class: "chart", style: `width:${W}px` });
  for (const t of ticks(lo, hi)) {
    root.append(svg("line", { x1: LEFT, x2: W - RIGHT, y1: y(t), y2: y(t), stroke: "#e5e7eb" }),
      svg("text", { x: LEFT - 6, y: y(t) + 3, "text-anchor": "end", "font-size": 9, fill: "#6b7280" }, short(t)));
  }
  root.append(...[first, last].map((s, i) => svg("text", { x: x(s), y: H - 6, "text-anchor": i ? "end" : "start",
    "font-size": 9, fill: "#6b7280" }, `step ${s}`)));
  names.forEach((n, i) => root.append(svg("path", { d: line(steps, series[n], x, y), fill: "none",
    stroke: COLORS[i % COLORS.length], "stroke-width": 1.5, "data-series": n }, svg("title", {}, n))));
  const lastValue = (n) => [...series[n]].reverse().find((v) => v != null);
  const legend = el("div", { class: "legend" }, names.map((n, i) => el("span", {},
    el("i", { style: `background:${COLORS[i % COLORS.length]}` }), `${n} ${short(lastValue(n))}`)));
  return el("div", { "data-testid": "curve", "data-stage": stage }, el("h3", {}, `${stage} · ${last} steps`), legend, root);
}

// A panel of the curves at `path`; `panel.refresh()` fetches and draws them again (a job still training).
export function curvesPanel(path) {
  const body = el("div", { class: "curves" }, el("div", { class: "empty" }, "Loading…"));
  const panel = el("div", { class: "panel", "data-testid": "training-curves" }, el("h2", {}, "Training curves"), body);
  panel.refresh = async () => {
    const { stages } = await api(path);
    const charts = stages.map(stageChart).filter(Boolean);
    body.replaceChildren(...(charts.length ? charts
      : [el("div", { class: "muted" }, "No training log yet: it is kept at each checkpoint and each stage's end.")]));
  };
  return panel;
}
