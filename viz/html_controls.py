"""What ``biped show --html`` adds to meshcat's static page: a title, and controls always in view.

meshcat's own animation controls sit in a folded menu; this page gets a bar at the bottom of
the window with a play / pause button, a time slider, the speed and a time stamp with the
phase's name (driving meshcat's ``viewer.animator``), and keeps the orthographic camera's
metre the same on both axes whatever the window's shape (``viewer.camera`` left / right follow
the window's aspect). Plain text in, plain text out; no network.
"""

from __future__ import annotations

import html as _html
import json
import re


def with_title(page: str, title: str) -> str:
    """The page with its ``<title>`` set to ``title`` (meshcat's is always "MeshCat")."""
    t = _html.escape(title)
    if re.search(r"<title>.*?</title>", page, flags=re.S):
        return re.sub(r"<title>.*?</title>", f"<title>{t}</title>", page, count=1, flags=re.S)
    return page.replace("<head>", f"<head><title>{t}</title>", 1)


_STYLE = """<style>
#biped-bar {position: fixed; left: 0; right: 0; bottom: 0; z-index: 10; display: flex; align-items: center;
  gap: 10px; padding: 6px 12px; background: rgba(255,255,255,0.92); border-top: 1px solid #bbb;
  font: 14px/1.2 sans-serif;}
#biped-bar button {font: inherit; min-width: 5.5em;}
#biped-bar input[type=range] {flex: 1;}
#biped-time {font-family: monospace; white-space: pre; min-width: 20em;}
#biped-title {position: fixed; left: 12px; top: 8px; z-index: 10; font: 15px sans-serif; color: #222;
  background: rgba(255,255,255,0.8); padding: 3px 6px; border-radius: 4px;}
</style>"""


def controls_html(duration: float, phases, half_height: float, controls: bool = True, title: str = "") -> str:
    """The bar (if ``controls``) and the camera-aspect script, to insert before ``</body>``."""
    bar = ""
    if controls:
        bar = (f'<div id="biped-bar"><button id="biped-play" type="button">pause</button>'
               f'<input id="biped-slider" type="range" min="0" max="{duration:.6f}" step="0.001" value="0" '
               f'aria-label="time (s)"><label>speed <select id="biped-speed"><option>1</option><option>0.5</option>'
               f'<option>0.25</option><option>0.1</option></select></label><span id="biped-time">t = 0.000 s</span>'
               f'</div>')
    script = """<script>
(function () {
  var HALF = %s, PHASES = %s, DURATION = %s;
  function fit() {
    var c = viewer.camera;
    if (c && c.isOrthographicCamera) {
      var a = window.innerWidth / Math.max(1, window.innerHeight);
      c.top = HALF; c.bottom = -HALF; c.left = -HALF * a; c.right = HALF * a;
      c.updateProjectionMatrix(); viewer.set_dirty();
    }
  }
  window.addEventListener("resize", function () { setTimeout(fit, 0); });
  fit(); setTimeout(fit, 50);
  var btn = document.getElementById("biped-play");
  if (!btn) return;
  var an = viewer.animator, slider = document.getElementById("biped-slider"),
      label = document.getElementById("biped-time"), speed = document.getElementById("biped-speed");
  function phase(t) {
    for (var i = PHASES.length - 1; i >= 0; i--) if (t >= PHASES[i][0] - 1e-9) return PHASES[i][2];
    return "";
  }
  function show(t) {
    var p = phase(t);
    label.textContent = "t = " + t.toFixed(3) + " s / " + DURATION.toFixed(3) + " s" + (p ? "   " + p : "");
  }
  btn.addEventListener("click", function () {
    if (an.playing) { an.pause(); btn.textContent = "play"; } else { an.play(); btn.textContent = "pause"; }
  });
  slider.addEventListener("input", function () {
    var t = parseFloat(slider.value);
    if (an.playing) { an.pause(); btn.textContent = "play"; }
    an.seek(t); an.display_progress(t); show(t);
  });
  speed.addEventListener("change", function () { an.mixer.timeScale = parseFloat(speed.value); });
  setInterval(function () {
    if (!an.playing) return;
    var t = an.time %% Math.max(DURATION, 1e-9);
    slider.value = t; show(t);
  }, 40);
  show(0);
})();
</script>""" % (json.dumps(float(half_height)), json.dumps([[float(a), float(b), str(n)] for a, b, n in phases]),
                 json.dumps(float(duration)))
    return _STYLE + bar + script
