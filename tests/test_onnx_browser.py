"""The browser route (docs/browser.md): an exported float32 CP in ONNX Runtime Web.

examples/browser/index.html, served by a local HTTP server on 127.0.0.1, runs in Debian's
headless Chromium (Playwright). Known answers: the page's greedy actions on 1,000 random
observations are the NumPy policy's (``MLPPolicy.act``); its signature input is, sample
for sample, the Python sampler's draws seen ``signature_lead`` ahead; a float64 export
is refused with a message naming ``--dtype float32``. Skipped without Playwright,
/usr/bin/chromium or the npm package (``make browser-deps``).
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

import cyberplayer

PAGE_DIR = Path(__file__).resolve().parents[1] / "examples" / "browser"
ORT = PAGE_DIR / "node_modules" / "onnxruntime-web" / "dist" / "ort.min.mjs"
CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-sync"]


class _Handler(SimpleHTTPRequestHandler):
    """The page's folder at /, the test's files at /data/; JavaScript and wasm typed."""

    extensions_map: ClassVar[dict[str, str]] = {
        **SimpleHTTPRequestHandler.extensions_map,
        ".js": "text/javascript",
        ".mjs": "text/javascript",
        ".wasm": "application/wasm",
        ".onnx": "application/octet-stream",
    }

    def __init__(self, *args: Any, data: Path, **kwargs: Any) -> None:
        self.data = data
        super().__init__(*args, directory=str(PAGE_DIR), **kwargs)

    def translate_path(self, path: str) -> str:
        if path.startswith("/data/"):
            return str(self.data / Path(path.split("?")[0]).name)
        return super().translate_path(path)

    def log_message(self, format: str, *args: Any) -> None:
        pass


@pytest.fixture
def served(tmp_path: Path) -> Iterator[str]:
    """The base URL of a server on a free port of 127.0.0.1, stopped afterwards."""
    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Handler, data=tmp_path))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


def _requirements() -> Any:
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip("/usr/bin/chromium not installed (make browser)")
    if not ORT.is_file():
        pytest.skip("onnxruntime-web not installed in examples/browser (make browser-deps)")
    return sync_api


ACT = """async ([flat, batch]) => {
  const {api, cp} = window.__cyberplayer;
  const q = await api.qValues(cp, Float32Array.from(flat), batch);
  const {index, acceleration} = await api.act(cp, Float32Array.from(flat), batch);
  return {q: Array.from(q), index: Array.from(index), acceleration: Array.from(acceleration)};
}"""

SIGNATURE = """() => {
  const {api, cp, samples} = window.__cyberplayer;
  return samples.velocity.map((_, j) => {
    const s = new api.SignatureInput(samples, cp.meta.signature_lead, j);
    return Array.from({length: s.length}, (_, k) => s.at(k));
  });
}"""

OBSERVATION = """() => {
  const {api, cp} = window.__cyberplayer;
  return Array.from(api.buildObservation(cp, 0.25, -0.5, [0.125, -0.375], [1.5, 0.75], 2.0));
}"""


def test_the_page_acts_as_the_policy_and_draws_the_pythons_signature(
    tmp_path: Path, served: str, cli: Any
) -> None:
    sync_api = _requirements()
    from cyberplayer.game.engine import signature_ahead
    from cyberplayer.game.presets import TARGET_VT, paper_vt
    from cyberplayer.learn.export import random_observations
    from cyberplayer.learn.signature_samples import draw_signature_velocities
    from cyberplayer.policy import build_observation

    model = cyberplayer.pretrained_policy_path()
    policy = cyberplayer.load_policy(model)
    r = cli(
        "export",
        model,
        "--dtype",
        "float32",
        "--out",
        tmp_path / "cp.onnx",
        "--signature-samples",
        tmp_path / "signature.json",
        "--signature-trials",
        "3",
        "--signature-duration",
        "15",
        "--seed",
        "7",
    )
    assert r.returncode == 0, r.stderr
    assert cli("export", model, "--out", tmp_path / "cp64.onnx").returncode == 0  # float64
    obs = random_observations(policy, 1000, np.random.default_rng(2026))
    obs[:, 1::2] *= 2.0  # velocities beyond the scaling's range, too
    obs32 = obs.astype(np.float32)
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page()
            page.goto(f"{served}/index.html?model=/data/cp.onnx&signature=/data/signature.json")
            page.wait_for_function("window.__cyberplayer.ready || window.__cyberplayer.error")
            assert page.evaluate("window.__cyberplayer.error") is None
            got = page.evaluate(ACT, [obs32.ravel().tolist(), len(obs32)])
            signature = np.array(page.evaluate(SIGNATURE))
            obs_page = page.evaluate(OBSERVATION)
            trial = page.evaluate("window.__cyberplayer.signature.trial")
            refused = page.evaluate(
                "window.__cyberplayer.api.loadCP('/data/cp64.onnx').then(() => null,"
                " (e) => e.message)"
            )
            page.goto(f"{served}/index.html?model=/data/cp64.onnx")
            page.wait_for_function("window.__cyberplayer.error")
            status = page.locator("#status").inner_text()
        finally:
            browser.close()
    # The greedy actions: identical to the NumPy policy's on the float64 observations.
    index = np.array(got["index"])
    np.testing.assert_array_equal(index, policy.act(obs))
    np.testing.assert_array_equal(got["acceleration"], policy.actions[index])
    q = np.array(got["q"]).reshape(len(obs), len(policy.actions))
    np.testing.assert_allclose(q, policy.q_values(obs), rtol=0, atol=1e-4)
    assert len(set(index.tolist())) >= 5  # the observations call for several actions
    # The signature input: the Python draws (trial j from child j of default_rng(7)),
    # seen signature_lead = 4 samples ahead.
    assert policy.signature_lead == 4
    draws = draw_signature_velocities(paper_vt(TARGET_VT).signature, 3, 15.0, 7)
    assert signature.shape == (3, 510)
    np.testing.assert_array_equal(signature, signature_ahead(draws, 4))
    assert 0 <= trial < 3
    # The page's observation layout is cyberplayer.policy's (two neighbours, one ghost).
    expected = build_observation(0.25, -0.5, [0.125, -0.375, 9], [1.5, 0.75, 9], [1, 1, 0])
    np.testing.assert_array_equal(obs_page, np.append(expected, 2.0))
    # A float64 file: one clear message, on the page and from the module.
    assert refused is not None and "float64" in refused and "--dtype float32" in refused
    assert status.startswith("error: ") and "--dtype float32" in status


def test_signature_samples_file_and_its_refusals(tmp_path: Path, cli: Any) -> None:
    """The JSON holds the draws of the named seed; bad requests write nothing."""
    import json

    from cyberplayer.game.presets import TARGET_VT, paper_vt
    from cyberplayer.learn.signature_samples import SAMPLES_FORMAT, draw_signature_velocities

    model = cyberplayer.pretrained_policy_path("closed_loop")
    out, sig = tmp_path / "cp.onnx", tmp_path / "sig.json"
    r = cli(
        "export",
        model,
        "--dtype",
        "float32",
        "--out",
        out,
        "--signature-samples",
        sig,
        "--signature-trials",
        "2",
        "--signature-duration",
        "3",
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(sig.read_text())
    assert doc["format"] == SAMPLES_FORMAT and doc["signature"] == "VT4"
    lead = cyberplayer.load_policy(model).signature_lead  # 0 for the closed-loop CP
    assert (doc["lead"], doc["dt"], doc["seed"], doc["units"]) == (lead, 0.03, 0, "units/s")
    draws = draw_signature_velocities(paper_vt(TARGET_VT).signature, 2, 3.0, 0)
    np.testing.assert_array_equal(np.array(doc["velocity"]), draws)  # JSON round trip exact
    assert draws.shape == (2, 105) and not np.array_equal(draws[0], draws[1])
    # Refusals: one line, status 2, nothing written.
    bad = tmp_path / "bad"
    for extra, message in (
        (["--signature-samples", sig], "already exists"),
        (["--signature-samples", bad / "cp.onnx"], "another file than --out"),
        (["--signature-samples", bad / "s.json", "--signature-trials", "101"], "1..100"),
        (["--signature-from", bad / "x.npz"], "needs --signature-samples"),
        (
            ["--signature-samples", bad / "s.json", "--signature-from", bad / "x.npz"],
            "no such file",
        ),
    ):
        r = cli("export", model, "--out", bad / "cp.onnx", *extra)
        assert r.returncode == 2 and message in r.stderr, (extra, r.stderr)
        assert r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1
        assert not bad.exists()
    # A CP without a signature input (the paper's): no samples to give it.
    from cyberplayer.learn.model_io import save_model
    from cyberplayer.policy import MLPPolicy

    paper_cp = MLPPolicy([np.ones((9, 4))], [np.zeros(9)], max_neighbours=1)
    plain = save_model(tmp_path / "plain.pt", paper_cp, {})
    r = cli("export", plain, "--out", bad / "cp.onnx", "--signature-samples", bad / "s.json")
    assert r.returncode == 2 and "no signature input" in r.stderr and not bad.exists()
