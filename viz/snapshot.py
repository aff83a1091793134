"""PNG of one instant of a scene, rendered offline by headless Chromium.

The page is the scene's self-contained static HTML (:meth:`RobotScene.static_html`, no
animation) written to a fresh temporary folder, plus a style rule that hides meshcat's control
panel. Chromium (Debian package ``chromium``, binary ``/usr/bin/chromium``) loads it from a
``file://`` URL with software WebGL (SwiftShader), no network use, a fresh profile, and writes
its screenshot. Nothing is fetched: the viewer script is inlined in the page.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from html import escape as html_escape
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
DEFAULT_SIZE = (960, 540)  # px, width x height
_HIDE_PANEL = "<style>.dg.main, .dg.ac { display: none !important; }</style>"


class SnapshotError(RuntimeError):
    """Chromium is missing, failed, or wrote no image."""


def find_chromium() -> str | None:
    """Path of a Chromium binary: $BIPED_CHROMIUM, /usr/bin/chromium, or chromium on PATH."""
    for cand in (os.environ.get("BIPED_CHROMIUM"), CHROMIUM, shutil.which("chromium"),
                 shutil.which("chromium-browser")):
        if cand and os.path.isfile(cand) and os.access(cand, os.X_OK):
            return cand
    return None


def chromium_command(binary: str, html: Path, png: Path, profile: Path, size: tuple[int, int],
                     budget_ms: int) -> list[str]:
    """The headless Chromium command line that screenshots ``html`` into ``png``."""
    w, h = size
    return [
        binary, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-extensions", "--disable-default-apps", "--mute-audio", "--hide-scrollbars",
        f"--user-data-dir={profile}", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        f"--screenshot={png}", f"--window-size={w},{h}", f"--virtual-time-budget={budget_ms}",
        html.resolve().as_uri(),
    ]


def render_html(html: str, png: str | Path, size: tuple[int, int] = DEFAULT_SIZE, budget_ms: int = 3000,
                timeout: float = 60.0, hide_panel: bool = True) -> Path:
    """Render an HTML page (text) to a PNG of ``size`` px with headless Chromium; return the PNG path.

    ``budget_ms`` is Chromium's virtual time budget (ms of page time before the screenshot);
    ``timeout`` (s) bounds the wall time of the browser.
    """
    binary = find_chromium()
    if binary is None:
        raise SnapshotError("chromium not found (Debian: apt-get install chromium); set BIPED_CHROMIUM to its path")
    png = Path(png).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    if hide_panel:
        html = html.replace("</body>", _HIDE_PANEL + "</body>", 1) if "</body>" in html else html + _HIDE_PANEL
    with tempfile.TemporaryDirectory(prefix="biped-snapshot-") as tmp:
        tmp = Path(tmp)
        page, shot, profile = tmp / "scene.html", tmp / "shot.png", tmp / "profile"
        page.write_text(html)
        cmd = chromium_command(binary, page, shot, profile, size, budget_ms)
        try:
            proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, timeout=timeout,
                                  stdin=subprocess.DEVNULL, cwd=tmp)
        except subprocess.TimeoutExpired:
            raise SnapshotError(f"chromium did not finish within {timeout} s") from None
        if proc.returncode != 0 or not shot.is_file() or shot.stat().st_size == 0:
            tail = proc.stderr.decode(errors="replace").strip().splitlines()[-5:]
            raise SnapshotError(f"chromium exited {proc.returncode} without a screenshot: " + " | ".join(tail))
        from biped.control.formats.jsonio import write_bytes_atomic

        write_bytes_atomic(png, shot.read_bytes())  # not a move: across file systems that is a copy
    return png


def snapshot(scene, png: str | Path, motion=None, t: float | None = None, size: tuple[int, int] = DEFAULT_SIZE,
             com_path: bool = True, footsteps: bool = True, **render_kw) -> Path:
    """PNG of a :class:`~biped.viz.meshcat_view.RobotScene` at one instant.

    With a motion, the scene is framed on the whole motion and posed at time ``t`` (s; default
    its first sample); without, the scene is rendered as it stands.
    """
    scene.clear_animation()
    label = ""
    if motion is not None:
        t = float(motion.t[0]) if t is None else float(t)
        scene.describe(motion)
        scene.frame(motion, aspect=size[0] / size[1])
        scene.markers(motion, com_path, footsteps)
        scene.aim_at(motion, t)
        scene.show_instant(motion, t)
        span = next((p for p in reversed(motion.phases) if p.t0 - 1e-12 <= t <= p.t1 + 1e-12), None)
        phase = span.name.replace("_", " ") if span is not None else ""
        label = (f'<div style="position:fixed;left:10px;top:8px;font:15px monospace;background:rgba(255,255,255,.85);'
                 f'padding:3px 6px;border:1px solid #bbb;border-radius:4px">t = {t - float(motion.t[0]):.3f} s<br>'
                 f'{html_escape(motion.mechanism.replace("_", " "))}{": " + html_escape(phase) if phase else ""}</div>')
    page = scene.static_html()
    if label:
        page = page.replace("</body>", label + "</body>", 1) if "</body>" in page else page + label
    return render_html(page, png, size=size, **render_kw)
