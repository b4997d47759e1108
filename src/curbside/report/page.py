"""``build_report``: one self-contained, offline HTML page of a run's products.

The page inlines plotly.js (its gl3d partial bundle, 1.7 MB, MIT, shipped in ``assets/``) and the
data, and embeds the run's pictures, so the single file can be mailed or opened from a USB stick
with no network: a 3D view of each cloud (classes toggle from the legend, colour by class /
intensity / RGB), a top-view map per frame of clouds and vector layers, the metrics, tables and
pictures, and a link to every product.
"""
from __future__ import annotations

import base64
import csv
import html
import json
import logging
import os
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from .. import params
from ..io.registry import atomic_output
from .discover import Products, find_products, read_json
from .figures import cloud_3d, group_layers, map_2d
from .layers import read_cloud_sample, read_csv_layer, read_vectors

log = logging.getLogger(__name__)

PLOTLY_ASSET = "plotly-gl3d.min.js"


@dataclass(frozen=True)
class ReportLimits:
    """How much of a folder a page holds (its size grows with each)."""

    points_3d: int = field(default=200_000, metadata={
        "help": "points drawn in all 3D views together (a random sample)", "range": (1, 5_000_000)})
    points_map: int = field(default=1_000_000, metadata={
        "help": "points read per cloud for the top-view map pictures", "range": (1, 50_000_000)})
    max_clouds: int = field(default=4, metadata={
        "help": "clouds given a 3D view (each is a WebGL context; browsers allow about 16)", "range": (0, 12), "strict_lower": False})
    table_rows: int = field(default=40, metadata={"help": "rows shown of each CSV table (the file is linked)",
                                                  "range": (1, 100_000)})
    embed_images_mb: float = field(default=20.0, metadata={
        "help": "pictures up to this many MB in total are embedded in the page; more are linked",
        "range": (0, None), "strict_lower": False})
    seed: int = field(default=0, metadata={"help": "seed of the random point samples", "range": (0, None),
                                      "strict_lower": False})

    def __post_init__(self):
        params.validate(self)


def plotly_js() -> str:
    """The bundled plotly.js (gl3d partial bundle), read from the package."""
    return resources.files("curbside.report").joinpath("assets", PLOTLY_ASSET).read_text(encoding="utf-8")


def build_report(out_path_or_dir, title: str | None = None, limits: ReportLimits | None = None,
                 output=None) -> Path:
    """Write the report page of a folder's products, or of one output file and its sidecars.

    Parameters
    ----------
    out_path_or_dir : str or Path
        A folder a command wrote (page: ``<folder>/report.html``, covering its subfolders), or one
        of its output files (page: ``<stem>.report.html`` beside it, covering the files whose
        names start with its stem).
    title : str, optional
        The page's title (default: "curbside report: <folder name>").
    limits : ReportLimits, optional
        Points drawn, rows shown, pictures embedded.
    output : str or Path, optional
        Where the page goes instead of ``<folder>/report.html`` (its links are relative to it).

    Returns
    -------
    Path
        The written page.
    """
    products = find_products(out_path_or_dir)
    source = Path(out_path_or_dir)
    default = "report.html" if source.is_dir() else f"{source.name.split('.')[0]}.report.html"
    path = Path(output) if output is not None else products.root / default
    products.exclude(path)
    return write_page(products, path, title or f"curbside report: {products.root.resolve().name}", limits)


def write_page(products: Products, path, title: str, limits: ReportLimits | None = None) -> Path:
    """Write the report page of ``products`` to ``path`` (atomically).

    Parameters
    ----------
    products : Products
        What was found in the folder (:func:`curbside.report.discover.find_products`).
    path : str or Path
        The HTML page to write; links in it are relative to its folder.
    title : str
        The page's title.
    limits : ReportLimits, optional
        How much of the folder the page holds.

    Returns
    -------
    Path
        ``path``.
    """
    limits = limits or ReportLimits()
    path = Path(path)
    t0 = time.perf_counter()
    clouds, cloud_errors = _read_clouds(products, limits)
    vectors, vector_errors = _read_all_vectors(products)
    vectors = place_geographic(vectors, clouds)
    spec = {"clouds3d": [], "maps": []}
    shown = pick_3d(clouds, products.root, limits.max_clouds)
    per_cloud = limits.points_3d // max(len(shown), 1)
    for layer in shown:
        fig = cloud_3d(layer, per_cloud, limits.seed)
        fig["file"] = _rel(layer.path, products.root)
        spec["clouds3d"].append(fig)
    for group in group_layers(clouds, vectors, products.root):
        spec["maps"].append(map_2d(group, products.root))
    body = [_header(title, products),
            _section_3d(spec, clouds, limits, cloud_errors),
            _section_maps(spec, vector_errors),
            _section_metrics(products, path.parent),
            _section_tables(products, path.parent, limits),
            _section_images(products, path.parent, limits),
            _section_products(products, path.parent)]
    page = _TEMPLATE.format(title=html.escape(title), style=_STYLE, body="\n".join(body),
                            plotly=plotly_js().replace("</script", "<\\/script"),
                            spec=json.dumps(spec, separators=(",", ":")).replace("</", "<\\/"), script=_SCRIPT)
    with atomic_output(path) as tmp:
        Path(tmp).write_text(page, encoding="utf-8")
    log.info("report %s: %d clouds, %d vector layers, %d maps in %.1f s", path, len(clouds), len(vectors),
             len(spec["maps"]), time.perf_counter() - t0)
    return path


def pick_3d(clouds: list, root: Path, n: int) -> list:
    """The clouds given a 3D view: the richest of each top-level folder first (most classes, then most
    points: a classified product over its raw input), then the next richest; in file order."""
    def richness(c):
        return (len(c.class_names), c.n_points)

    by_folder: dict[str, list] = {}
    for c in clouds:
        rel = Path(_rel(c.path, root))
        by_folder.setdefault(rel.parts[0] if len(rel.parts) > 1 else "", []).append(c)
    first = [max(group, key=richness) for group in by_folder.values()]
    rest = sorted((c for c in clouds if all(c is not f for f in first)), key=richness, reverse=True)
    chosen = (sorted(first, key=richness, reverse=True) + rest)[:n]
    return [c for c in clouds if any(c is k for k in chosen)]


def place_geographic(vectors: list, clouds: list) -> list:
    """Vector layers in longitude/latitude (RFC 7946 GeoJSON) drawn in the projected CRS of the clouds
    they fall on: reprojected with pyproj, so they line up with the cloud instead of a map in degrees."""
    from .figures import _gap
    from .layers import to_crs

    projected = {c.frame.key: c.frame.crs for c in clouds if c.frame.has_crs and _projected(c.frame.crs)}
    placed = []
    for v in vectors:
        if v.frame.has_crs and not _projected(v.frame.crs) and projected:
            for key, crs in projected.items():
                moved = to_crs(v, crs)
                near = [c for c in clouds if c.frame.key == key and _gap(c.bounds, moved.bounds) <= 50.0]
                if near:
                    moved.note = (f"{_rel(v.path, near[0].path.parent)}: reprojected from {v.frame.label} "
                                  f"to {moved.frame.label} (pyproj) to lie on {near[0].path.name}")
                    v = moved
                    break
        placed.append(v)
    return placed


def _projected(crs) -> bool:
    horizontal = crs.sub_crs_list[0] if crs.is_compound else crs
    return bool(horizontal.is_projected)


def _read_clouds(products: Products, limits: ReportLimits):
    clouds, errors = [], []
    for p in products.clouds:
        try:
            clouds.append(read_cloud_sample(p, limits.points_map, limits.seed))
        except Exception as exc:  # one unreadable product must not cost the page; it is named there
            errors.append(f"{_rel(p, products.root)}: not drawn ({type(exc).__name__}: {exc})")
    return clouds, errors


def _read_all_vectors(products: Products):
    layers, errors = [], []
    for p in products.vectors:
        try:
            layers.extend(read_vectors(p))
        except ImportError as exc:
            errors.append(f"{_rel(p, products.root)}: not drawn ({exc.name or exc} is not installed)")
        except Exception as exc:  # as above: named on the page, not fatal
            errors.append(f"{_rel(p, products.root)}: not drawn ({type(exc).__name__}: {exc})")
    for p in [*products.tables, *products.poses]:
        try:
            layer = read_csv_layer(p)
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            errors.append(f"{_rel(p, products.root)}: tracks not drawn ({type(exc).__name__}: {exc})")
            continue
        if layer is not None:
            layers.append(layer)
    return layers, errors


def _rel(p: Path, root: Path) -> str:
    try:
        return Path(p).resolve().relative_to(Path(root).resolve()).as_posix()
    except ValueError:
        return str(p)


def _href(p: Path, page_dir: Path) -> str:
    """``p`` relative to the page's folder (``../x`` where the page is written elsewhere)."""
    return Path(os.path.relpath(Path(p).resolve(), Path(page_dir).resolve())).as_posix()


def _link(p: Path, page_dir: Path) -> str:
    rel = _href(p, page_dir)
    return f"<a href='{html.escape(rel)}'>{html.escape(rel)}</a>"


def _header(title: str, products: Products) -> str:
    from .. import __version__

    return (f"<h1>{html.escape(title)}</h1><p class='meta'>folder {html.escape(str(products.root.resolve()))} · "
            f"curbside {html.escape(__version__)} · {time.strftime('%Y-%m-%d %H:%M')}</p>"
            "<nav><a href='#view3d'>3D</a> <a href='#maps'>maps</a> <a href='#metrics'>metrics</a> "
            "<a href='#tables'>tables</a> <a href='#pictures'>pictures</a> <a href='#products'>products</a></nav>")


def _section_3d(spec: dict, clouds, limits: ReportLimits, errors: list[str]) -> str:
    parts = ["<h2 id='view3d'>3D view</h2>"]
    if not spec["clouds3d"]:
        parts.append("<p>No point cloud (LAS/LAZ/COPC) in this folder.</p>")
    for k, fig in enumerate(spec["clouds3d"]):
        options = "".join(f"<option value='{m}'>{m}</option>" for m in fig["colours"])
        parts.append(f"<h3>{html.escape(fig['file'])}</h3><p>colour by <select class='colour' data-fig='{k}'>"
                     f"{options}</select> · click a class in the legend to hide it, double-click to show it alone</p>"
                     f"<div class='plot3d' id='cloud3d-{k}'></div>")
    if len(clouds) > limits.max_clouds:
        parts.append(f"<p>{len(clouds) - limits.max_clouds} more clouds are listed under products.</p>")
    parts += [f"<p class='warn'>{html.escape(e)}</p>" for e in errors]
    return "\n".join(parts)


def _section_maps(spec: dict, errors: list[str]) -> str:
    parts = ["<h2 id='maps'>Maps (top view)</h2>"]
    if not spec["maps"]:
        parts.append("<p>No cloud or vector product to map.</p>")
    for k, m in enumerate(spec["maps"]):
        parts.append(f"<h3>map {k + 1}: {html.escape(m['frame'])}</h3>")
        parts += [f"<p class='warn'>{html.escape(n)}</p>" for n in m["notes"]]
        parts.append(f"<p><label><input type='checkbox' class='cloudpic' data-map='{k}' checked> cloud picture</label>"
                     " · click a layer in the legend to hide it</p>"
                     f"<div class='plot2d' id='map-{k}'></div>")
    parts += [f"<p class='warn'>{html.escape(e)}</p>" for e in errors]
    return "\n".join(parts)


def _flatten(doc, prefix: str = "", out=None, limit: int = 400) -> list[tuple[str, str]]:
    """A JSON document's scalar leaves as (dotted key, value) rows; long lists are summarised."""
    out = [] if out is None else out
    if len(out) >= limit:
        return out
    if isinstance(doc, dict):
        for k, v in doc.items():
            _flatten(v, f"{prefix}.{k}" if prefix else str(k), out, limit)
    elif isinstance(doc, list):
        if len(doc) > 12 or any(isinstance(v, (dict, list)) for v in doc[:1]) and len(doc) > 6:
            out.append((prefix, f"[{len(doc)} items]"))
        else:
            for i, v in enumerate(doc):
                _flatten(v, f"{prefix}[{i}]", out, limit)
    else:
        value = f"{doc:.4g}" if isinstance(doc, float) else str(doc)
        out.append((prefix, value))
    return out


def _section_metrics(products: Products, page_dir: Path) -> str:
    parts = ["<h2 id='metrics'>Metrics (JSON)</h2>"]
    docs = [(p, read_json(p)) for p in products.metrics]
    docs = [(p, d) for p, d in docs if d is not None]
    if not docs:
        parts.append("<p>No JSON metrics in this folder.</p>")
    for p, doc in docs:
        rows = _flatten(doc)
        body = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in rows)
        parts.append(f"<details{' open' if len(rows) <= 40 else ''}><summary>{_link(p, page_dir)} "
                     f"({len(rows)} values)</summary><table class='kv'>{body}</table></details>")
    return "\n".join(parts)


def _section_tables(products: Products, page_dir: Path, limits: ReportLimits) -> str:
    parts = ["<h2 id='tables'>Tables (CSV)</h2>"]
    if not products.tables and not products.poses:
        parts.append("<p>No CSV tables in this folder.</p>")
    for p in [*products.tables, *products.poses]:
        try:
            with open(p, newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            parts.append(f"<p class='warn'>{_link(p, page_dir)}: unreadable ({html.escape(str(exc))})</p>")
            continue
        if not rows:
            continue
        head, data = rows[0], rows[1:]
        shown = data[: limits.table_rows]
        table = ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"
                 + "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in shown)
                 + "</table>")
        more = f", first {len(shown)} shown" if len(data) > len(shown) else ""
        parts.append(f"<details{' open' if len(data) <= limits.table_rows else ''}><summary>{_link(p, page_dir)} "
                     f"({len(data)} rows{more})</summary><div class='scroll'>{table}</div></details>")
    return "\n".join(parts)


def _section_images(products: Products, page_dir: Path, limits: ReportLimits) -> str:
    parts = ["<h2 id='pictures'>Pictures</h2>"]
    if not products.images:
        parts.append("<p>No pictures in this folder.</p>")
        return "\n".join(parts)
    total = sum(p.stat().st_size for p in products.images)
    embed = total <= limits.embed_images_mb * 1e6
    parts.append("<div class='grid'>")
    for p in products.images:
        rel = _href(p, page_dir)
        src = ("data:image/png;base64," + base64.b64encode(p.read_bytes()).decode("ascii")) if embed else rel
        parts.append(f"<figure><a href='{html.escape(rel)}'><img src='{html.escape(src)}' alt='{html.escape(rel)}'></a>"
                     f"<figcaption>{html.escape(rel)}</figcaption></figure>")
    parts.append("</div>")
    return "\n".join(parts)


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n} B"


def _section_products(products: Products, page_dir: Path) -> str:
    rows = "".join(f"<tr><td>{_link(p, page_dir)}</td><td class='num'>{_size(p.stat().st_size)}</td></tr>"
                   for p in products.all_files())
    rows += "".join(f"<tr><td>{_link(d, page_dir)}/ ({n} frame {'clouds' if _has_frame_clouds(d) else 'files'}, "
                    f"each in its sensor frame)</td><td class='num'>{n} files</td></tr>"
                    for d, n in sorted(products.frame_folders.items()))
    return f"<h2 id='products'>Products</h2><table>{rows}</table>"


def _has_frame_clouds(folder: Path) -> bool:
    return any(p.name.split(".")[0].isdigit() and p.name.lower().endswith((".las", ".laz")) for p in folder.iterdir())


_STYLE = """
body{font-family:system-ui,sans-serif;max-width:1200px;margin:1.5em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}h3{font-size:1.05em}
.meta{color:#666;font-size:.9em}nav a{margin-right:1em}.warn{color:#a33}
table{border-collapse:collapse;font-size:.85em}td,th{border:1px solid #ddd;padding:.2em .5em;text-align:left}
td.num{text-align:right}.scroll{overflow-x:auto}details{margin:.4em 0}
img{max-width:100%;border:1px solid #ddd}.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(420px,1fr));gap:.8em}
.plot3d,.plot2d{border:1px solid #ddd;margin-bottom:1em}
"""

_TEMPLATE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title><style>{style}</style>
<script>{plotly}</script></head><body>
{body}
<script type="application/json" id="report-spec">{spec}</script>
<script>{script}</script>
</body></html>
"""

# Decodes the typed arrays, draws every figure, wires the colour switch and the picture toggle;
# sets body[data-ready] when every figure is drawn (the browser test waits on it).
_SCRIPT = r"""
(function(){
var spec = JSON.parse(document.getElementById('report-spec').textContent);
var TYPES = {f4: Float32Array, u1: Uint8Array};
function decode(rec){
  var bin = atob(rec.b64), bytes = new Uint8Array(bin.length);
  for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new TYPES[rec.dtype](bytes.buffer);
}
function plain(v){ return (v && typeof v === 'object' && v.b64 !== undefined) ? decode(v) : v; }
function rgbStrings(a){
  var out = new Array(a.length / 3);
  for (var i = 0; i < out.length; i++) out[i] = 'rgb(' + a[3*i] + ',' + a[3*i+1] + ',' + a[3*i+2] + ')';
  return out;
}
var pending = [];
spec.clouds3d.forEach(function(fig, k){
  fig.data.forEach(function(t){ t.x = plain(t.x); t.y = plain(t.y); t.z = plain(t.z); });
  pending.push(Plotly.newPlot('cloud3d-' + k, fig.data, fig.layout, {responsive: true, displaylogo: false}));
});
document.querySelectorAll('select.colour').forEach(function(sel){
  sel.addEventListener('change', function(){
    var k = +sel.dataset.fig, fig = spec.clouds3d[k], mode = sel.value, cols = fig.colours[mode];
    var colours = cols.map(function(c){
      if (mode === 'class') return c;
      var a = decode(c);
      return mode === 'rgb' ? rgbStrings(a) : Array.from(a);
    });
    var update = {'marker.color': colours};
    if (mode === 'intensity') { update['marker.colorscale'] = 'Greys'; update['marker.cmin'] = 0;
                                update['marker.cmax'] = 255; update['marker.reversescale'] = true; }
    Plotly.restyle('cloud3d-' + k, update);
  });
});
spec.maps.forEach(function(m, k){
  pending.push(Plotly.newPlot('map-' + k, m.data, m.layout, {responsive: true, displaylogo: false, scrollZoom: true}));
});
document.querySelectorAll('input.cloudpic').forEach(function(box){
  box.addEventListener('change', function(){
    var k = +box.dataset.map;
    if (spec.maps[k].layout.images.length) Plotly.relayout('map-' + k, {'images[0].visible': box.checked});
  });
});
Promise.all(pending).then(function(){ document.body.dataset.ready = '1'; },
                          function(err){ document.body.dataset.ready = 'error'; console.error(err); });
})();
"""
