// Metrics of a run, whatever their nesting: every dict of per-sequence dicts becomes a table (and a bar
// chart of its headline columns), every flat dict of numbers a one-row table.
import { el, svg } from "/web/app.js";

const PERCENT = new Set(["HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr", "MOTA", "MOTP", "IDF1",
  "IDP", "IDR", "delta1", "delta2", "delta3"]);
const HEADLINE = [["HOTA", "#2563eb"], ["MOTA", "#f59e0b"], ["IDF1", "#10b981"], ["delta1", "#2563eb"],
  ["delta2", "#f59e0b"], ["delta3", "#10b981"]];

const isNumbers = (o) => o && typeof o === "object" && !Array.isArray(o) && Object.keys(o).length > 0 &&
  Object.values(o).every((v) => typeof v === "number" || v === null);
const isTable = (o) => o && typeof o === "object" && Object.keys(o).length > 0 && Object.values(o).every(isNumbers);

export function collectTables(metrics, path = []) {
  if (isTable(metrics)) return [{ title: path.join(" / ") || "Metrics", rows: metrics }];
  if (isNumbers(metrics)) return [{ title: path.join(" / ") || "Metrics", rows: { all: metrics } }];
  if (!metrics || typeof metrics !== "object") return [];
  return Object.entries(metrics).flatMap(([k, v]) => collectTables(v, [...path, k]));
}

// A run's HOTA, MOTA and IDF1 in percent (its first table's combined row), "—" before it is evaluated.
export const headline = (run) => {
  const table = collectTables(run.metrics ?? {})[0];
  const combined = table && (table.rows.COMBINED ?? Object.values(table.rows)[0]);
  return ["HOTA", "MOTA", "IDF1"].map((c) => (combined?.[c] == null ? "—" : (100 * combined[c]).toFixed(1)));
};

const show = (col, v) => (v == null ? "—" : PERCENT.has(col) ? (100 * v).toFixed(2) :
  Number.isInteger(v) ? String(v) : v.toFixed(3));

function table({ rows }) {
  const names = Object.keys(rows);
  const columns = [...new Set(names.flatMap((n) => Object.keys(rows[n])))];
  return el("table", { class: "data metrics" },
    el("thead", {}, el("tr", {}, el("th", {}, "Sequence"), columns.map((c) => el("th", { class: "num" },
      PERCENT.has(c) ? `${c} %` : c)))),
    el("tbody", {}, names.map((n) => el("tr", {}, el("td", { class: n === "COMBINED" ? "mono" : null },
      n === "COMBINED" ? el("strong", {}, n) : n), columns.map((c) => el("td", { class: "num" }, show(c, rows[n][c])))))));
}

// Grouped bars, one group per sequence, for the headline ratio columns the table has.
function chart({ rows }) {
  const names = Object.keys(rows);
  const series = HEADLINE.filter(([c]) => names.some((n) => typeof rows[n][c] === "number"));
  if (!series.length) return null;
  const groupW = Math.max(48, series.length * 16 + 20), h = 180, left = 36, bottom = 36;
  const width = left + names.length * groupW + 10;
  const y = (v) => h - bottom - (h - bottom - 10) * Math.max(0, Math.min(1, v));
  const root = svg("svg", { viewBox: `0 0 ${width} ${h}`, class: "chart", style: `width:${Math.min(width * 1.4, 560)}px`,
    "data-testid": "metrics-chart" });
  for (const t of [0, 0.25, 0.5, 0.75, 1]) {
    root.append(svg("line", { x1: left, x2: width - 4, y1: y(t), y2: y(t), stroke: "#e5e7eb" }),
      svg("text", { x: left - 6, y: y(t) + 3, "text-anchor": "end", "font-size": 9, fill: "#6b7280" }, `${t * 100}`));
  }
  names.forEach((n, i) => {
    const x0 = left + i * groupW + 10;
    series.forEach(([c, color], j) => {
      const v = rows[n][c];
      if (typeof v !== "number") return;
      root.append(svg("rect", { x: x0 + j * 16, y: y(v), width: 12, height: h - bottom - y(v), fill: color, rx: 2 },
        svg("title", {}, `${n} ${c}: ${(100 * v).toFixed(2)}%`)));
    });
    root.append(svg("text", { x: x0 + (series.length * 16) / 2, y: h - bottom + 14, "text-anchor": "middle",
      "font-size": 10, fill: "#374151" }, n.length > 10 ? `${n.slice(0, 9)}…` : n));
  });
  const legend = el("div", { class: "legend" }, series.map(([c, color]) => el("span", {}, el("i", { style: `background:${color}` }), c)));
  return el("div", {}, legend, root);
}

export function metricsPanels(metrics) {
  const tables = collectTables(metrics);
  if (!tables.length) return [el("div", { class: "panel empty" }, "No metrics for this run (it has no ground truth, or evaluation has not run).")];
  return tables.map((t) => el("div", { class: "panel", "data-testid": "metrics-table" }, el("h2", {}, t.title),
    el("div", { class: "row" }, el("div", { class: "fit" }, table(t)), chart(t))));
}
