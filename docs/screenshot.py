"""Screenshot a page of `ela ui` (the MLflow UI) with headless Chromium, as the README's pictures were made.

Chromium here is Qt WebEngine's, rendering offscreen with SwiftShader (WebGL included), so it needs no
display, GPU or browser download: in a virtual environment of its own,

    python -m venv /tmp/shot && /tmp/shot/bin/pip install PyQt6 PyQt6-WebEngine
    ela ui --port 5077 &
    url='http://127.0.0.1:5077/#/compare-runs?runs=["<run id>","<run id>"]&experiments=["<id>"]'
    /tmp/shot/bin/python docs/screenshot.py "$url" docs/img/mlflow-compare-cliprt.png --size 1600x2450

``--click X,Y`` clicks the button at that point once the page has settled (the default closes MLflow's
assistant panel, whose close button sits there at 1600 px wide); ``--wait`` is how long it settles.
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("QTWEBENGINE_DISABLE_SANDBOX", "1")
os.environ.setdefault(
    "QTWEBENGINE_CHROMIUM_FLAGS",
    "--no-sandbox --use-gl=angle --use-angle=swiftshader --enable-unsafe-swiftshader --ignore-gpu-blocklist",
)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url")
    parser.add_argument("out", help="PNG to write")
    parser.add_argument("--size", default="1600x2450", help="viewport WIDTHxHEIGHT in px")
    parser.add_argument("--wait", type=float, default=15.0, help="seconds the page settles before the shot")
    parser.add_argument("--click", default="1564,35", help="X,Y of a button to click first ('' for none)")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))

    from PyQt6.QtCore import QSize, QTimer, QUrl
    from PyQt6.QtWebEngineWidgets import QWebEngineView
    from PyQt6.QtWidgets import QApplication

    app = QApplication(["screenshot"])
    view = QWebEngineView()
    view.resize(QSize(width, height))
    view.show()
    saved = []

    def shoot() -> None:
        saved.append(view.grab().save(args.out))
        app.quit()

    def settled() -> None:
        if args.click:
            x, y = (int(v) for v in args.click.split(","))
            view.page().runJavaScript(f"document.elementFromPoint({x}, {y})?.closest('button')?.click()")
        QTimer.singleShot(4000, shoot)

    def loaded(ok: bool) -> None:
        if not ok:
            print(f"screenshot: could not load {args.url} (is `ela ui` running?)", file=sys.stderr)
            app.quit()
            return
        QTimer.singleShot(int(args.wait * 1000), settled)

    view.loadFinished.connect(loaded)
    view.load(QUrl(args.url))
    QTimer.singleShot(int((args.wait + 120) * 1000), app.quit)
    app.exec()
    if saved and saved[0]:
        print(f"screenshot: {args.out}")
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
