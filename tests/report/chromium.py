"""Open a page in headless Chromium over the DevTools protocol (tornado's websocket client, a
dependency of dask.distributed): console errors, failed loads, image states and a screenshot."""
from __future__ import annotations

import asyncio
import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

from tornado.websocket import websocket_connect

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


async def _inspect(ws_url: str, url: str, shot: Path, width: int, max_height: int, scale: float) -> dict:
    ws = await websocket_connect(ws_url, max_message_size=256 << 20)
    ids = iter(range(1, 10**6))
    errors: list[str] = []
    pending: dict[int, asyncio.Future] = {}
    loaded = asyncio.get_running_loop().create_future()

    async def reader():
        while True:
            msg = await ws.read_message()
            if msg is None:
                return
            m = json.loads(msg)
            if "id" in m and m["id"] in pending:
                pending.pop(m["id"]).set_result(m)
                continue
            meth, p = m.get("method"), m.get("params", {})
            if meth == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                errors.append("console: " + " ".join(str(a.get("value", a.get("description"))) for a in p["args"]))
            elif meth == "Runtime.exceptionThrown":
                errors.append("exception: " + p["exceptionDetails"].get("text", ""))
            elif meth == "Log.entryAdded" and p["entry"].get("level") == "error":
                errors.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
            elif meth == "Network.loadingFailed":
                errors.append(f"network: {p.get('errorText')}")
            elif meth == "Page.loadEventFired" and not loaded.done():
                loaded.set_result(True)

    task = asyncio.create_task(reader())

    async def call(method, **params):
        i = next(ids)
        fut = asyncio.get_running_loop().create_future()
        pending[i] = fut
        await ws.write_message(json.dumps({"id": i, "method": method, "params": params}))
        r = await asyncio.wait_for(fut, 60)
        if "error" in r:
            raise RuntimeError(f"{method}: {r['error']}")
        return r.get("result", {})

    for d in ("Page", "Runtime", "Log", "Network"):
        await call(f"{d}.enable")
    await call("Emulation.setDeviceMetricsOverride", width=width, height=900, deviceScaleFactor=1, mobile=False)
    await call("Page.navigate", url=url)
    await asyncio.wait_for(loaded, 60)
    await asyncio.sleep(0.3)      # let late console messages arrive
    imgs = await call("Runtime.evaluate", returnByValue=True, expression=(
        "Array.from(document.images).map(i => ({src: i.getAttribute('src'), complete: i.complete, "
        "width: i.naturalWidth}))"))
    tables = await call("Runtime.evaluate", returnByValue=True, expression="document.querySelectorAll('table').length")
    pres = await call("Runtime.evaluate", returnByValue=True,
                      expression="Array.from(document.querySelectorAll('pre')).map(p => p.textContent.includes('|---'))")
    metrics = await call("Page.getLayoutMetrics")
    size = metrics.get("cssContentSize") or metrics["contentSize"]
    h = min(int(size["height"]), max_height)
    shotr = await call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                       clip={"x": 0, "y": 0, "width": width, "height": h, "scale": scale})
    shot.write_bytes(base64.b64decode(shotr["data"]))
    task.cancel()
    ws.close()
    return {"errors": errors, "images": imgs["result"]["value"], "tables": tables["result"]["value"],
            "pre_tables": pres["result"]["value"], "height": int(size["height"])}


def inspect_page(path: Path, shot: Path, width: int = 1240, max_height: int = 9000, scale: float = 0.75) -> dict:
    """Load ``path`` (an HTML file); return console/network errors, images, table count; write a PNG."""
    exe = chromium()
    user = Path(tempfile.mkdtemp(prefix="qadasim-chromium-"))
    proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={user}", "--remote-debugging-port=0", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = user / "DevToolsActivePort"
        t0 = time.time()
        while not (port_file.is_file() and port_file.read_text().strip()):
            if time.time() - t0 > 30 or proc.poll() is not None:
                raise RuntimeError("chromium did not start its DevTools endpoint")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        targets = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10))
        ws_url = next(t["webSocketDebuggerUrl"] for t in targets if t["type"] == "page")
        return asyncio.run(_inspect(ws_url, Path(path).resolve().as_uri(), Path(shot), width, max_height, scale))
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(user, ignore_errors=True)
