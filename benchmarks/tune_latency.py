"""lapgrasp tune in the browser: from a slider change to the updated plots, median over many moves.

Starts ``lapgrasp tune SCENARIO`` on a free loopback port, as a user would,
opens it in headless Chromium (Debian's, through Playwright's
``executable_path``) and moves the k_i slider through BokehJS's document (what
the slider does when released). Each move is timed in the page, with
``performance.now()``, from the change to

- ``data``: the run's new columns applied in the page (the server simulated
  the whole run and sent it);
- ``painted``: two animation frames later (the plots drawn).

The moves start once the page's first 3-D replay is in, and are 0.3 s apart,
inside the page's 0.8 s replay debounce, so no replay is rebuilt between them
(one is after the last); the page takes the replay down at the first move,
since it shows the settings before it. The browser's 2-D
canvas is rasterised on the CPU (``--disable-accelerated-2d-canvas``):
SwiftShader's emulation of a GPU canvas takes about 0.6 s a frame here, which
no desktop browser does. The browser and the server share this machine's
cores.

``--screenshot FILE`` also writes a PNG of the first scenario's page.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

#: Chromium as the tests and this benchmark drive it (see the module docstring).
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-accelerated-2d-canvas"]
#: Targets of the tuning issue [ms]: Section 5, 30 s; UR5, 10 s.
TARGETS = {"paper-fig7": 100.0, "ur5-10s": 300.0}

_MOVE = """async (v) => {
  const doc = Bokeh.documents[0];
  const run = doc.get_model_by_name('run');
  const slider = doc.get_model_by_name('ki');
  const t0 = performance.now();
  let data = null;
  const applied = new Promise((resolve) => {
    const cb = () => { data = performance.now(); run.change.disconnect(cb); resolve(); };
    run.change.connect(cb);
  });
  slider.value = v; slider.value_throttled = v;
  await applied;
  await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
  return [data - t0, performance.now() - t0];
}"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class TuneServer:
    """``lapgrasp tune`` in a subprocess on a free port; :meth:`stop` ends it."""

    def __init__(self, scenario: str, save_dir: Path, host: str | None = None, timeout: float = 180.0):
        self.port = free_port()
        cmd = [sys.executable, "-m", "lapgrasp", "tune", scenario, "--port", str(self.port), "--save-dir",
               str(save_dir)] + (["--host", host] if host else [])
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.url = None
        self.lines: list[str] = []  # what it printed up to its URL (warnings included)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            if "http://" in line:
                self.url = line.split()[-1]
                break
        if self.url is None:
            self.stop()
            raise RuntimeError(f"lapgrasp tune printed no URL: {''.join(self.lines)}")
        # keep reading what it prints, so a full pipe never blocks the server
        threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True).start()

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def open_page(browser, url: str, size=(1500, 1150)):
    """The tuning page, once its first run is shown."""
    page = browser.new_page(viewport={"width": size[0], "height": size[1]})
    page.goto(url)
    page.wait_for_function("() => window.Bokeh && Bokeh.documents.length > 0 && "
                           "Bokeh.documents[0].get_model_by_name('readout') !== null", timeout=120000)
    return page


def measure(browser, url: str, moves: int, pause: float = 0.3) -> list[tuple[float, float]]:
    """(data applied, painted) [ms] for ``moves`` changes of k_i."""
    page = open_page(browser, url)
    # the first replay (or the note that there is none) is in: from here on moves 0.3 s apart rebuild none
    page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('replay').text !== ''", timeout=120000)
    time.sleep(1.0)
    out = []
    for i in range(moves):
        out.append(tuple(page.evaluate(_MOVE, -0.4 + 0.02 * i)))
        time.sleep(pause)
    page.close()
    return out


def ur5_scenario(folder: Path) -> Path:
    """ur5-tremor run for 10 s, as a scenario file."""
    import tomli_w

    from lapgrasp.scenarios import load_scenario

    spec = dict(load_scenario("ur5-tremor").spec)
    spec.update(duration=10.0, name="ur5-10s")
    path = folder / "ur5-10s.toml"
    path.write_text(tomli_w.dumps(spec), encoding="utf-8")
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=15, help="slider moves per scenario")
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    parser.add_argument("--scenarios", nargs="+", default=list(TARGETS), choices=list(TARGETS))
    parser.add_argument("--screenshot", metavar="PNG", help="write a screenshot of the first scenario's page")
    ns = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    rows = []
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=ns.chromium, args=CHROMIUM_ARGS)
        try:
            for name in ns.scenarios:
                source = str(ur5_scenario(Path(tmp))) if name == "ur5-10s" else name
                server = TuneServer(source, Path(tmp))
                try:
                    times = measure(browser, server.url, ns.moves)
                    if ns.screenshot and name == ns.scenarios[0]:
                        page = open_page(browser, server.url)
                        time.sleep(3.0)  # the replay, built after the first run
                        page.screenshot(path=ns.screenshot)
                        page.close()
                finally:
                    server.stop()
                rows.append((name, statistics.median(t[0] for t in times), statistics.median(t[1] for t in times),
                             max(t[1] for t in times), len(times)))
        finally:
            browser.close()
    print("lapgrasp tune latency, slider change to updated page, headless chromium on this machine")
    print(f"{'scenario':<14}{'data [ms]':>11}{'painted [ms]':>14}{'worst [ms]':>12}{'moves':>7}{'target [ms]':>13}"
          f"  verdict")
    for name, data, painted, worst, n in rows:
        target = TARGETS[name]
        verdict = "met" if painted <= target else "NOT met"
        print(f"{name:<14}{data:>11.0f}{painted:>14.0f}{worst:>12.0f}{n:>7}{target:>13.0f}  {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
