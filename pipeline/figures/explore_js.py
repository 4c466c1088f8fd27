"""The page's two CustomJS callbacks (``cascade explore``, docs/explore.md): small on purpose.

:data:`FILTER_JS` copies the kept rows of the combinations table into the points' source and
states the count; :data:`SELECT_JS` slices the selected combination's IMF levels and its plane
out of the embedded arrays (:mod:`pipeline.figures.explore_data`) and draws the thresholds.
"""

from __future__ import annotations

FILTER_JS = """
// a number as Python's format '.3g' writes it (the page's first text): 0.01, 100, 1e-05
const g3 = (x) => {
  const e = x === 0 ? 0 : Math.floor(Math.log10(Math.abs(x)));
  if (e >= -4 && e < 3) return String(Number(x.toPrecision(3)));
  const [m, p] = x.toExponential(2).split('e');
  const sign = p[0] === '-' ? '-' : '+';
  return String(Number(m)) + 'e' + sign + p.replace(/^[-+]/, '').padStart(2, '0');
};
const d = combos.data;
const n = d.combo.length;
const lo = Math.pow(10, band.value[0]);
const hi = Math.pow(10, band.value[1]);
box.bottom = lo;
box.top = hi;
const show_over = options.active.includes(0);
const only_band = options.active.includes(1);
const keep = [];
let forming = 0, n_over = 0;
for (let i = 0; i < n; i++) {
  let ok = true;
  for (const [dim, group] of Object.entries(groups)) {
    if (!group.active.includes(d['i_' + dim][i])) { ok = false; break; }
  }
  if (ok && !show_over && d.over[i] === 'yes') ok = false;
  const inside = d.Mdot_ratio[i] >= lo && d.Mdot_ratio[i] <= hi;
  if (ok && only_band && !inside) ok = false;
  if (ok) {
    keep.push(i);
    if (inside && d.over[i] !== 'yes') forming++;  // docs/thresholds.md#forming
    if (d.over[i] === 'yes') n_over++;
  }
}
const out = {};
for (const key of Object.keys(d)) {
  const col = d[key];
  out[key] = keep.map((i) => col[i]);
}
points.selected.indices = [];
points.data = out;
count.text = '<b data-shown="' + keep.length + '">' + keep.length + '</b> of ' + n +
  ' combinations with an IMF peak shown; ' + forming + ' forming (trusted peak, rate inside ' +
  g3(lo) + '..' + g3(hi) + '); ' + n_over +
  ' above the mass-loading limit.';
"""

SELECT_JS = """
const idx = points.selected.indices;
const empty = {D: [], I: [], N: [], Phibar: [], lower: [], upper: []};
if (idx.length === 0) {
  imf.data = empty; within.data = {D: [], I: []}; above.data = {D: [], I: []};
  peak.data = {D: [], I: []}; whisker.data = {D: [], lower: [], upper: []};
  image.data = {image: [], x: [], y: [], dw: [], dh: []};
  phi1.data = {x: [], y: []}; region.data = {x: [], y: []};
  s_min.visible = false; phi2.visible = false;
  selected.text = 'Select a point (click it) to see its IMF and thresholds.';
  return;
}
if (idx.length > 1) {  // a click on overlapping points: keep the first (this runs again)
  points.selected.indices = [idx[0]];
  return;
}
const c = points.data.combo[idx[0]];
const a = combos.data;
const L = levels.data;
const start = a.imf_start[c], count = a.imf_count[c];
const D = [], I = [], N = [], Ph = [], lower = [], upper = [];
const wD = [], wI = [], oD = [], oI = [];
for (let j = start; j < start + count; j++) {
  D.push(L.D_km[j]); I.push(L.I_P[j]); N.push(L.N[j]); Ph.push(L.Phibar[j]);
  if (L.Phibar[j] <= phi_limit) { wD.push(L.D_km[j]); wI.push(L.I_P[j]); }
  else { oD.push(L.D_km[j]); oI.push(L.I_P[j]); }
  if (L.I_P_stderr !== undefined) {
    const se = L.I_P_stderr[j];
    lower.push(Math.max(L.I_P[j] - se, L.I_P[j] * 1e-3));
    upper.push(L.I_P[j] + se);
  }
}
imf.data = {D: D, I: I, N: N, Phibar: Ph};
if (D.length) {
  const lg = (v) => Math.log10(v);
  const dl = Math.min(...D.map(lg)), dh = Math.max(...D.map(lg));
  const il = Math.min(...(lower.length ? lower : I).map(lg));
  const ih = Math.max(...(upper.length ? upper : I).map(lg));
  ix.start = Math.pow(10, dl - 0.2); ix.end = Math.pow(10, dh + 0.2);
  iy.start = Math.pow(10, il - 0.3); iy.end = Math.pow(10, ih + 0.3);
}
within.data = {D: wD, I: wI};
above.data = {D: oD, I: oI};
whisker.data = lower.length ? {D: D, lower: lower, upper: upper} : {D: [], lower: [], upper: []};
peak.data = {D: [a.D_peak_km[c]], I: [a.I_P_peak[c]]};
// the plane of (St_L, N_peak): quantised log10 density per decade^2
const k = a.plane[c];
const q = planes.data.q[k];
const [nc, ns] = q.shape;
const top = planes.data.top[k];
const step = decades / 254.0;
const floor = top - decades;
const values = new Float32Array(nc * ns);
let r0 = nc, r1 = -1, c0 = ns, c1 = -1;
for (let i = 0; i < nc; i++) {
  for (let j = 0; j < ns; j++) {
    const v = q[i * ns + j];
    if (v === 0) { values[i * ns + j] = NaN; continue; }
    values[i * ns + j] = floor + (v - 1) * step;
    if (i < r0) r0 = i; if (i > r1) r1 = i; if (j < c0) c0 = j; if (j > c1) c1 = j;
  }
}
const img = Bokeh.require('core/util/ndarray').ndarray(values, {dtype: 'float32', shape: [nc, ns]});
const m = a.log10_mean_phi[c];
const width = (grid_hi - grid_lo) / ns;
image.data = {image: [img], x: [grid_lo], y: [grid_lo + m], dw: [grid_hi - grid_lo],
              dh: [grid_hi - grid_lo]};
mapper.low = floor; mapper.high = top;
const ls = a.log10_s_min[c], lp2 = a.log10_phi2[c], lc1 = a.log10_phi1_over_S[c];
let x0 = grid_lo, x1 = grid_hi, y0 = grid_lo + m, y1 = grid_hi + m;
if (r1 >= 0) {
  x0 = grid_lo + c0 * width; x1 = grid_lo + (c1 + 1) * width;
  y0 = grid_lo + m + r0 * width; y1 = grid_lo + m + (r1 + 1) * width;
}
// widen the view to the thresholds near the probability (within 4 decades)
const near = (v, lo, hi) => v >= lo - 4 && v <= hi + 4;
if (near(ls, x0, x1)) { x0 = Math.min(x0, ls); x1 = Math.max(x1, ls); }
if (near(lp2, y0, y1)) { y0 = Math.min(y0, lp2); y1 = Math.max(y1, lp2); }
// and leave room above Phi_2 and right of S_min, where the forming region lies
x1 = Math.max(x1, ls + 1.5); y1 = Math.max(y1, lp2 + 1.5);
x0 -= 0.5; x1 += 0.5; y0 -= 0.5; y1 += 0.5;
jx.start = x0; jx.end = x1; jy.start = y0; jy.end = y1;
phi1.data = {x: [x0, x1], y: [lc1 + x0, lc1 + x1]};
s_min.location = ls; s_min.visible = true;
phi2.location = lp2; phi2.visible = true;
// forming region: S >= S_min and Phi >= max(Phi_1(S), Phi_2), in log10 units
const xs = [ls], ys = [Math.max(lc1 + ls, lp2)];
const knee = lp2 - lc1;
if (knee > ls && knee < x1) { xs.push(knee); ys.push(lp2); }
xs.push(x1); ys.push(Math.max(lc1 + x1, lp2));
xs.push(x1); ys.push(Math.max(y1, ys[ys.length - 1])); xs.push(ls); ys.push(Math.max(y1, ys[0]));
region.data = ls < x1 ? {x: xs, y: ys} : {x: [], y: []};
selected.text = '<b data-combo="' + c + '">' + a.label[c] + '</b>: D_peak ' + a.D_text[c] +
  ', Mdot_pa/Mdot_goal ' + a.M_text[c] + ', peak level N = ' + a.N_peak[c] + ' (' +
  a.clump_text[c] + '); ' + a.flags[c] + '. IMF: ' + count + ' levels with I_P > 0.';
"""
