"""Headless Chromium for tests, driven over the DevTools protocol on a pipe.

One browser process per test (``--headless=new``, software WebGL through SwiftShader),
commanded with ``--remote-debugging-pipe``: JSON messages separated by NUL bytes, the browser
reading on its fd 3 and writing on its fd 4. Every call has a deadline: a browser that does
not answer fails the test with the method, the wait and the browser's stderr — never a hang.
Pages are opened in browser contexts of their own (separate storage: two viewers, as two
browsers would be), and screenshots are taken whenever the test says.
"""
from __future__ import annotations

import base64
import io
import json
import os
import select
import shutil
import subprocess
import tempfile
import time

import numpy as np

WINDOW = (1000, 700)
#: Run ``requestAnimationFrame`` callbacks at most every %g ms: a page that redraws its 3D
#: scene on every display frame would spend a core on software WebGL; the scene shown is the
#: same, only redrawn less often.
_THROTTLE = """(() => {
  const raf = window.requestAnimationFrame.bind(window);
  window.requestAnimationFrame = (cb) => {
    const asked = performance.now();
    return raf(function tick(t) {
      window.__frames = (window.__frames || 0) + 1;
      if (t - asked >= %g) cb(t); else raf(tick);
    });
  };
})();"""


class BrowserError(AssertionError):
    """The browser did not answer in time, answered with an error, or died."""


class Browser:
    """A headless Chromium; ``open(url)`` gives a :class:`Page`. Use as a context manager."""

    def __init__(self, chromium: str, *, timeout_s: float = 30.0, max_fps: float = 10.0) -> None:
        self.timeout_s, self.max_fps = timeout_s, max_fps
        self._profile = tempfile.mkdtemp(prefix='am_chromium_')
        self._stderr = tempfile.TemporaryFile()
        to_child, self._w = os.pipe()
        self._r, from_child = os.pipe()

        def fds() -> None:                    # the child's fd 3 reads, fd 4 writes
            os.dup2(to_child, 3)
            os.dup2(from_child, 4)
        self.proc = subprocess.Popen(
            [chromium, '--headless=new', '--no-sandbox', '--enable-unsafe-swiftshader',
             '--use-angle=swiftshader', f'--window-size={WINDOW[0]},{WINDOW[1]}',
             '--remote-debugging-pipe', '--disable-background-networking',
             '--disable-component-update', '--disable-sync', '--no-first-run',
             '--disable-background-timer-throttling', '--disable-renderer-backgrounding',
             '--disable-backgrounding-occluded-windows', f'--user-data-dir={self._profile}',
             'about:blank'],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=self._stderr,
            preexec_fn=fds, pass_fds=(3, 4, to_child, from_child))
        os.close(to_child)
        os.close(from_child)
        self._next_id = 0
        self._buf = b''
        self.events: list[dict] = []

    def __enter__(self) -> 'Browser':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.call('Browser.close', timeout_s=5.0)
            except BrowserError:
                pass
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for fd in (self._r, self._w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._stderr.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def stderr_tail(self) -> str:
        self._stderr.seek(0)
        return self._stderr.read().decode(errors='replace')[-1500:]

    def call(self, method: str, params: dict | None = None, *, session: str | None = None,
             timeout_s: float | None = None) -> dict:
        """Send one command and wait for its answer (events that arrive meanwhile are kept
        in ``events``). Raises :class:`BrowserError` past ``timeout_s``."""
        self._next_id += 1
        msg = {'id': self._next_id, 'method': method, 'params': params or {}}
        if session:
            msg['sessionId'] = session
        try:
            os.write(self._w, json.dumps(msg).encode() + b'\0')
        except OSError as exc:
            raise BrowserError(f'chromium: cannot send {method} ({exc}): '
                               f'{self.stderr_tail()}') from None
        wait = self.timeout_s if timeout_s is None else timeout_s
        end = time.monotonic() + wait
        while True:
            for reply in self._messages(end, method, wait):
                if reply.get('id') == self._next_id:
                    if 'error' in reply:
                        raise BrowserError(f'chromium: {method} failed: {reply["error"]}')
                    return reply.get('result', {})
                self.events.append(reply)

    def _messages(self, end: float, method: str, wait: float):
        """The complete messages that arrive before ``end`` (at least one, or raise)."""
        while b'\0' not in self._buf:
            left = end - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                state = ('exited %s' % self.proc.returncode if self.proc.poll() is not None
                         else f'no answer in {wait:g} s')
                raise BrowserError(f'chromium: {method}: {state}; stderr: {self.stderr_tail()}')
            ready, _, _ = select.select([self._r], [], [], min(left, 0.5))
            if ready:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise BrowserError(f'chromium closed the pipe during {method}: '
                                       f'{self.stderr_tail()}')
                self._buf += chunk
        *done, self._buf = self._buf.split(b'\0')
        return [json.loads(m) for m in done]

    def open(self, url: str, *, max_fps: float | None = None) -> 'Page':
        """A new page in a browser context of its own, navigated to ``url``."""
        ctx = self.call('Target.createBrowserContext')['browserContextId']
        target = self.call('Target.createTarget', {'url': 'about:blank',
                                                   'browserContextId': ctx})['targetId']
        session = self.call('Target.attachToTarget', {'targetId': target,
                                                      'flatten': True})['sessionId']
        page = Page(self, ctx, target, session)
        page.call('Emulation.setDeviceMetricsOverride', {
            'width': WINDOW[0], 'height': WINDOW[1], 'deviceScaleFactor': 1, 'mobile': False})
        page.call('Page.enable')
        fps = self.max_fps if max_fps is None else max_fps
        if fps:
            page.call('Page.addScriptToEvaluateOnNewDocument', {'source': _THROTTLE % (
                1000.0 / fps)})
        page.call('Page.navigate', {'url': url})
        return page


class Page:
    """One open page (one viewer): evaluate script, take screenshots, close."""

    def __init__(self, browser: Browser, context: str, target: str, session: str) -> None:
        self.browser, self.context, self.target, self.session = browser, context, target, session

    def call(self, method: str, params: dict | None = None, **kw) -> dict:
        return self.browser.call(method, params, session=self.session, **kw)

    def text(self) -> str:
        """The page's visible text (``document.body.innerText``; '' before there is one)."""
        r = self.call('Runtime.evaluate', {
            'expression': 'document.body ? document.body.innerText : ""',
            'returnByValue': True})
        return r.get('result', {}).get('value', '') or ''

    def screenshot(self, path=None) -> np.ndarray:
        """The page's pixels now (RGB, int16), saved as PNG at ``path`` if given."""
        from PIL import Image
        data = base64.b64decode(self.call('Page.captureScreenshot', {'format': 'png'})['data'])
        if path is not None:
            with open(path, 'wb') as f:
                f.write(data)
        return np.asarray(Image.open(io.BytesIO(data)).convert('RGB'), dtype=np.int16)

    def close(self) -> None:
        self.browser.call('Target.closeTarget', {'targetId': self.target})
        self.browser.call('Target.disposeBrowserContext', {'browserContextId': self.context})
