"""The validation report opened in a real headless browser (Debian's chromium, installed by the
Makefile): every image decodes and every link resolves, and the files are readable by others."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess

from synthetic_bop import make_dataset

from binsight.config.schema import load_config
from binsight.validate.run import validate

# Injected into a copy of the page: after load, which images did not decode and which links did not load.
CHECK = """<script>
window.addEventListener('load', () => {
  const bad = [];
  for (const img of document.images) if (!img.complete || img.naturalWidth === 0) bad.push('img ' + img.src);
  const links = document.querySelectorAll('a[href]');
  for (const a of links) {
    const x = new XMLHttpRequest();
    try { x.open('GET', a.href, false); x.send(); if (!x.responseText.length) bad.push('empty ' + a.href); }
    catch (e) { bad.push('link ' + a.href + ' ' + e); }
  }
  document.body.setAttribute('data-check', JSON.stringify({images: document.images.length, links: links.length, bad}));
});
</script>"""


def test_every_image_of_the_report_decodes_and_every_link_resolves_in_chromium(tmp_path):
    chromium = shutil.which("chromium")
    assert chromium, "chromium not found: `make setup` installs Debian's chromium"
    data = make_dataset(tmp_path / "data", n_scenes=1, n_views=2, size=(320, 256), split="test", n_instances=3, seed=4)
    out = tmp_path / "report"
    validate(load_config(None, ["validate.min_visib_fract=0.3"]), data, None, out, oracle_only=True,
             log=lambda *a: None)
    page = (out / "index.html").read_text()
    (out / "check.html").write_text(page.replace("</body>", CHECK + "</body>"))
    r = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
                        "--virtual-time-budget=10000", "--dump-dom", (out / "check.html").as_uri()],
                       capture_output=True, text=True, timeout=120)
    found = re.search(r'data-check="([^"]*)"', r.stdout)
    assert found, (r.stdout[-2000:], r.stderr[-2000:])
    check = json.loads(html.unescape(found.group(1)))
    assert check["bad"] == []
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert check["images"] >= 4 and check["links"] >= 2 and len(pngs) >= check["images"]
    for p in out.iterdir():  # as the umask allows, not the temporary files' 0600
        assert p.stat().st_mode & 0o044, p
