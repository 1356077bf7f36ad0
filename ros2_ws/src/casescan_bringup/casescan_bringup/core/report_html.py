"""The self-contained ``report.html``: summary, figures and a 3D view of the heat maps.

Everything is inside the one file (figures as base64 PNG, the heat-map mesh as base64 binary
arrays, a small WebGL 1 viewer written for this report): it opens without a network, from
a mail attachment or a USB stick. The viewer draws the casing mesh with the vertex colours
of :mod:`casescan_bringup.core.heatmap` (coverage or thickness deviation, switchable),
lit by a head light, first seen from the largest uncovered region; drag turns the part
about its axis and tilts it, the wheel zooms, a double click resets the view
(``report.html#thickness`` or ``report.html?map=thickness`` opens on the thickness map).
"""
from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np

from .heatmap import NO_DATA_RGB, HeatMaps, deviation_lut

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.5em auto;
max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:.25em .6em;
text-align:right}th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
#view{width:100%;height:560px;background:#fbfbfb;border:1px solid #ccc;touch-action:none;
cursor:grab;display:block}
.bar{display:flex;gap:.6em;align-items:center;margin:.5em 0;flex-wrap:wrap}
button{padding:.3em .8em;border:1px solid #888;background:#fff;border-radius:3px;cursor:pointer}
button.on{background:#333;color:#fff}
.legend{display:flex;align-items:center;gap:.4em;font-size:.9em}
.sw{display:inline-block;width:1.1em;height:1.1em;border:1px solid #777;vertical-align:middle}
.grad{display:inline-block;width:180px;height:1.1em;border:1px solid #777}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
.note{color:#555;font-size:.9em}
"""

# The viewer: plain WebGL 1 (with OES_element_index_uint for large meshes), no libraries.
_JS = r"""
(function () {
  'use strict';
  var D = JSON.parse(document.getElementById('heat-data').textContent);
  var msg = document.getElementById('view-msg');
  function bytes(s) {
    var bin = atob(s), u8 = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) u8[i] = bin.charCodeAt(i);
    return u8;
  }
  var pos = new Float32Array(bytes(D.positions).buffer);
  var idx = new Uint32Array(bytes(D.indices).buffer);
  var cols = {};
  Object.keys(D.colours).forEach(function (k) { cols[k] = bytes(D.colours[k]); });
  var nrm = new Float32Array(pos.length);
  for (var f = 0; f < idx.length; f += 3) {
    var a = idx[f] * 3, b = idx[f + 1] * 3, c = idx[f + 2] * 3;
    var ux = pos[b] - pos[a], uy = pos[b + 1] - pos[a + 1], uz = pos[b + 2] - pos[a + 2];
    var vx = pos[c] - pos[a], vy = pos[c + 1] - pos[a + 1], vz = pos[c + 2] - pos[a + 2];
    var nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    [a, b, c].forEach(function (i) { nrm[i] += nx; nrm[i + 1] += ny; nrm[i + 2] += nz; });
  }
  var canvas = document.getElementById('view');
  var gl = canvas.getContext('webgl', {antialias: true, preserveDrawingBuffer: true});
  if (!gl || !gl.getExtension('OES_element_index_uint')) {
    msg.textContent = 'This browser has no WebGL: the 3D view is not available ' +
      '(the PLY and GLB files next to this report hold the same heat maps).';
    return;
  }
  function shader(type, src) {
    var s = gl.createShader(type);
    gl.shaderSource(s, src); gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  var prog = gl.createProgram();
  gl.attachShader(prog, shader(gl.VERTEX_SHADER,
    'attribute vec3 p; attribute vec3 n; attribute vec3 c; uniform mat4 mvp; ' +
    'uniform mat3 nm; varying vec3 vc; varying vec3 vn; void main() { ' +
    'gl_Position = mvp * vec4(p, 1.0); vn = nm * n; vc = c; }'));
  gl.attachShader(prog, shader(gl.FRAGMENT_SHADER,
    'precision mediump float; varying vec3 vc; varying vec3 vn; void main() { ' +
    'float d = abs(normalize(vn).z); gl_FragColor = vec4(vc * (0.45 + 0.55 * d), 1.0); }'));
  gl.linkProgram(prog);
  gl.useProgram(prog);
  function buffer(target, data) {
    var buf = gl.createBuffer();
    gl.bindBuffer(target, buf); gl.bufferData(target, data, gl.STATIC_DRAW);
    return buf;
  }
  function attribute(name, buf, type, normalized) {
    var loc = gl.getAttribLocation(prog, name);
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 3, type, normalized, 0, 0);
  }
  attribute('p', buffer(gl.ARRAY_BUFFER, pos), gl.FLOAT, false);
  attribute('n', buffer(gl.ARRAY_BUFFER, nrm), gl.FLOAT, false);
  var colourBuffers = {};
  Object.keys(cols).forEach(function (k) { colourBuffers[k] = buffer(gl.ARRAY_BUFFER, cols[k]); });
  buffer(gl.ELEMENT_ARRAY_BUFFER, idx);
  var uMvp = gl.getUniformLocation(prog, 'mvp'), uNm = gl.getUniformLocation(prog, 'nm');
  gl.enable(gl.DEPTH_TEST);

  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1,
            0, 0, 2 * far * near * nf, 0];
  }
  function lookAt(e, t, u) {
    var zx = e[0] - t[0], zy = e[1] - t[1], zz = e[2] - t[2], l = Math.hypot(zx, zy, zz);
    zx /= l; zy /= l; zz /= l;
    var xx = u[1] * zz - u[2] * zy, xy = u[2] * zx - u[0] * zz, xz = u[0] * zy - u[1] * zx;
    l = Math.hypot(xx, xy, xz); xx /= l; xy /= l; xz /= l;
    var yx = zy * xz - zz * xy, yy = zz * xx - zx * xz, yz = zx * xy - zy * xx;
    return [xx, yx, zx, 0, xy, yy, zy, 0, xz, yz, zz, 0,
            -(xx * e[0] + xy * e[1] + xz * e[2]), -(yx * e[0] + yy * e[1] + yz * e[2]),
            -(zx * e[0] + zy * e[1] + zz * e[2]), 1];
  }
  function multiply(a, b) {
    var o = new Array(16);
    for (var col = 0; col < 4; col++) for (var row = 0; row < 4; row++) {
      var s = 0;
      for (var k = 0; k < 4; k++) s += a[k * 4 + row] * b[col * 4 + k];
      o[col * 4 + row] = s;
    }
    return o;
  }
  var home = {az: D.view.azimuth, el: D.view.elevation, dist: D.view.distance};
  var cam = {az: home.az, el: home.el, dist: home.dist};
  // report.html#thickness or report.html?map=thickness opens on the thickness map
  var hash = window.location.hash.slice(1) ||
    (window.location.search.match(/[?&]map=(\w+)/) || [])[1] || '';
  var current = cols[hash] ? hash : D.initial, pending = false;
  function draw() {
    pending = false;
    var w = canvas.clientWidth, h = canvas.clientHeight, dpr = window.devicePixelRatio || 1;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    }
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0.984, 0.984, 0.984, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    var ce = Math.cos(cam.el);
    var eye = [cam.dist * ce * Math.cos(cam.az), cam.dist * ce * Math.sin(cam.az),
               cam.dist * Math.sin(cam.el)];
    var v = lookAt(eye, [0, 0, 0], [0, 0, 1]);
    var p = perspective(0.6, canvas.width / Math.max(1, canvas.height), cam.dist / 50,
                        cam.dist * 10);
    gl.uniformMatrix4fv(uMvp, false, new Float32Array(multiply(p, v)));
    gl.uniformMatrix3fv(uNm, false, new Float32Array([v[0], v[1], v[2], v[4], v[5], v[6],
                                                      v[8], v[9], v[10]]));
    attribute('c', colourBuffers[current], gl.UNSIGNED_BYTE, true);
    gl.drawElements(gl.TRIANGLES, idx.length, gl.UNSIGNED_INT, 0);
  }
  function redraw() { if (!pending) { pending = true; requestAnimationFrame(draw); } }
  var drag = null;
  canvas.addEventListener('pointerdown', function (e) {
    drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener('pointerup', function () { drag = null; });
  canvas.addEventListener('pointermove', function (e) {
    if (!drag) return;
    cam.az -= (e.clientX - drag[0]) * 0.01;
    cam.el = Math.max(-1.5, Math.min(1.5, cam.el + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY]; redraw();
  });
  canvas.addEventListener('wheel', function (e) {
    e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); redraw();
  }, {passive: false});
  canvas.addEventListener('dblclick', function () {
    cam.az = home.az; cam.el = home.el; cam.dist = home.dist; redraw();
  });
  window.addEventListener('resize', redraw);
  function select(name) {
    current = name;
    document.querySelectorAll('[data-map]').forEach(function (el) {
      var on = el.getAttribute('data-map') === name;
      if (el.tagName === 'BUTTON') el.className = on ? 'on' : '';
      else el.style.display = on ? '' : 'none';
    });
    redraw();
  }
  document.querySelectorAll('button[data-map]').forEach(function (b) {
    b.addEventListener('click', function () { select(b.getAttribute('data-map')); });
  });
  select(current);
})();
"""


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode('ascii')


def _rgb(c: Any) -> str:
    return f'rgb({int(c[0])},{int(c[1])},{int(c[2])})'


def view_azimuth(summary: Mapping[str, Any]) -> float:
    """Azimuth the 3D view looks from: at the largest uncovered region of a wall, rad.

    :returns: the middle azimuth of the largest uncovered region (of all walls), or -0.9 rad
        (a three-quarter view) when everything is covered.
    """
    regions = [r for c in (summary.get('coverage') or {}).values()
               for r in c.get('largest_uncovered_regions') or []]
    if not regions:
        return -0.9
    r = max(regions, key=lambda x: x['area_m2'])
    span = (r['theta_end_deg'] - r['theta_start_deg']) % 360.0
    return float(np.radians(r['theta_start_deg'] + 0.5 * span))


def viewer_data(heat: HeatMaps, azimuth: float = -0.9) -> dict[str, Any]:
    """Return the viewer's JSON: centred float32 positions, uint32 faces, uint8 colours.

    :param azimuth: azimuth of the initial view point, rad (workpiece frame).
    """
    v = np.asarray(heat.mesh.vertices, dtype=float)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    radius = float(np.linalg.norm(v - centre, axis=1).max())
    colours = {'coverage': _b64(heat.coverage_rgb.astype(np.uint8))}
    if np.isfinite(heat.deviation).any():
        colours['thickness'] = _b64(heat.deviation_rgb.astype(np.uint8))
    return {'positions': _b64((v - centre).astype('<f4')),
            'indices': _b64(np.asarray(heat.mesh.faces, dtype='<u4')),
            'colours': colours, 'initial': 'coverage',
            'view': {'azimuth': azimuth, 'elevation': 0.45, 'distance': 3.2 * radius}}


def _legend(heat: HeatMaps) -> str:
    s = heat.scales()
    c = s['coverage']
    low, high = _rgb(c['covered_low_rgb']), _rgb(c['covered_high_rgb'])
    parts = [
        '<div class="legend" data-map="coverage">'
        f'<span class="sw" style="background:{_rgb(c["uncovered_rgb"])}"></span> uncovered '
        f'(under {100 * c["uncovered_below"]:.0f} % of the cell\'s design samples measured)'
        f'&nbsp; {100 * c["uncovered_below"]:.0f} %<span class="grad" style="background:'
        f'linear-gradient(to right,{low},{high})"></span>100 % covered &nbsp;'
        f'<span class="sw" style="background:{_rgb(c["no_data_rgb"])}"></span> no value</div>']
    if np.isfinite(heat.deviation).any():
        lut = deviation_lut(11)
        stops = ','.join(_rgb(x) for x in lut)
        lim = s['thickness_deviation']['limit_m'] * 1e6
        parts.append(
            '<div class="legend" data-map="thickness">thinner '
            f'&minus;{lim:g} µm<span class="grad" style="background:linear-gradient(to right,'
            f'{stops})"></span>+{lim:g} µm thicker (measured &minus; design; beyond the '
            'range saturated) &nbsp;'
            f'<span class="sw" style="background:{_rgb(NO_DATA_RGB)}"></span> not measured</div>')
    return ''.join(parts)


def _number(value: Any, digits: int) -> str:
    return '' if value is None else f'{value:.{digits}f}'


def _table(rows: list[tuple[str, ...]], head: Optional[tuple[str, ...]] = None) -> str:
    out = ['<table>']
    if head:
        out.append('<tr>' + ''.join(f'<th>{html.escape(h)}</th>' for h in head) + '</tr>')
    for row in rows:
        out.append('<tr>' + ''.join(f'<td>{html.escape(str(x))}</td>' for x in row) + '</tr>')
    out.append('</table>')
    return ''.join(out)


def report_html(summary: Mapping[str, Any], figures: Mapping[str, Path],
                heat: Optional[HeatMaps]) -> str:
    """Return the report page.

    :param summary: the report summary (``SessionReport.summary``).
    :param figures: name -> PNG file to inline.
    :param heat: the heat maps for the 3D view, or None (no view).
    :returns: the HTML text.
    """
    from .report import summary_rows
    body = ['<h1>casescan scan session report</h1>']
    bag = summary.get('bag') or {}
    if bag.get('path'):
        body.append(f'<p class="note">Bag: <code>{html.escape(str(bag["path"]))}</code></p>')
    body.append(_table([(k, v) for k, v in summary_rows(dict(summary))], ('quantity', 'value')))
    if heat is not None:
        view = summary.get('heatmaps', {})
        rates = ''.join(
            f'<li>{html.escape(s)} wall: reconstruction rate {100 * c["reconstruction_rate"]:.2f}'
            f' %, drawn covered {100 * view.get("covered_by_colour", {}).get(s, 0.0):.2f} % '
            'of its area</li>' for s, c in summary.get('coverage', {}).items())
        buttons = '<button data-map="coverage">coverage</button>'
        if np.isfinite(heat.deviation).any():
            buttons += '<button data-map="thickness">thickness deviation</button>'
        body += ['<h2>Heat maps on the part</h2>',
                 f'<div class="bar">{buttons}<span class="note">drag: turn and tilt, wheel: '
                 'zoom, double click: reset</span></div>',
                 _legend(heat), '<canvas id="view"></canvas><p id="view-msg" class="note"></p>',
                 f'<ul class="note">{rates}<li>mesh: {len(heat.mesh.vertices)} vertices, '
                 f'{len(heat.mesh.faces)} triangles, spacing {heat.spacing * 1e3:g} mm; each '
                 'vertex shows the value of the report map cell it lies in</li></ul>']
    cov = summary.get('coverage', {})
    if cov:
        body.append('<h2>Coverage</h2>')
        rows = list(cov.items()) + list((summary.get('sections') or {}).items())
        body.append(_table([(s, f'{100 * c["reconstruction_rate"]:.3f} %', c.get('samples', ''),
                             c.get('points', ''), _number(c.get('density_points_per_cm2'), 1),
                             c.get('uncovered_regions', '')) for s, c in rows],
                           ('surface', 'rate', 'samples', 'points', 'density [pts/cm²]',
                            'uncovered regions')))
        for s, c in cov.items():
            if c.get('largest_uncovered_regions'):
                body.append(f'<p>Largest uncovered regions, {html.escape(s)} wall:</p>')
                body.append(_table(
                    [(f'{r["area_m2"] * 1e4:.2f}', f'{r["theta_start_deg"]:.1f}',
                      f'{r["theta_end_deg"]:.1f}', f'{r["z_min_m"]:.3f}', f'{r["z_max_m"]:.3f}')
                     for r in c['largest_uncovered_regions']],
                    ('area [cm²]', 'θ from [°]', 'θ to [°]', 'z from [m]', 'z to [m]')))
    if figures:
        body.append('<h2>Figures</h2>')
        for name, path in figures.items():
            data = base64.b64encode(Path(path).read_bytes()).decode('ascii')
            body.append(f'<figure><img alt="{html.escape(name)}" '
                        f'src="data:image/png;base64,{data}"><figcaption class="note">'
                        f'{html.escape(Path(path).name)}</figcaption></figure>')
    script = ''
    if heat is not None:
        data = json.dumps(viewer_data(heat, view_azimuth(summary))).replace('</', '<\\/')
        script = (f'<script type="application/json" id="heat-data">{data}</script>'
                  f'<script>{_JS}</script>')
    return ('<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            '<meta name="viewport" content="width=device-width,initial-scale=1">'
            f'<title>casescan report</title><style>{_CSS}</style></head><body>'
            + '\n'.join(body) + script + '</body></html>\n')
