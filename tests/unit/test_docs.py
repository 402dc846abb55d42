"""The documentation: the site builds with `mkdocs build --strict`, opens in headless Chromium
without console errors, its references hold every `rfca` flag and campaign key, README is the
short front door, the changelog names the running version, and no page tells work history."""
from __future__ import annotations

import argparse
import functools
import http.server
import re
import shutil
import subprocess
import sys
import threading
import tomllib
from pathlib import Path

import pytest

import rfca
from rfca import campaign, reference
from rfca.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[2]
MKDOCS = Path(sys.executable).with_name("mkdocs")
HISTORY = re.compile(r"session [0-9]|sessions? [0-9]+-[0-9]+|issue [0-9]+|session-?[0-9]+", re.I)
HISTORY_PATHS = ("README.md", "docs", "rfca", "tests", "scripts", "bench", "campaigns")


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    built = subprocess.run([str(MKDOCS), "build", "--strict", "--site-dir", str(out)], cwd=ROOT,
                           capture_output=True, text=True, timeout=600,
                           env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"})
    assert built.returncode == 0, built.stdout + built.stderr
    assert "WARNING" not in built.stderr, built.stderr
    return out


def test_the_site_builds_strict_with_every_page(site):
    for page in yaml_nav_pages():
        stem = page[:-3]
        if stem.endswith(("index", "README")):
            html = site / Path(stem).parent / "index.html"
        else:
            html = site / stem / "index.html"
        assert html.exists(), page
    assert (site / "reference" / "api" / "index.html").read_text().count("doc-heading") > 50


def yaml_nav_pages() -> list[str]:
    """The pages mkdocs.yml's nav lists."""
    return re.findall(r"(?:^|: |- )([\w/.-]+\.md)$", (ROOT / "mkdocs.yml").read_text(), re.M)


def _section(html: str, heading_id: str) -> str:
    """The HTML from a heading with this id to the next heading of the same level."""
    start = re.search(rf'<h([23]) id="{re.escape(heading_id)}"', html)
    assert start, heading_id
    end = re.compile(rf"<h{start.group(1)} ").search(html, start.end())
    return html[start.end():end.start() if end else len(html)]


def _parser_flags() -> dict[str, list[str]]:
    """Every option string (or positional name) of every command, from the live parser."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {name: [s for a in p._actions if not isinstance(a, argparse._HelpAction)
                   for s in (a.option_strings or [a.dest])]
            for name, p in sub.choices.items()}


def test_every_flag_of_every_command_is_in_the_reference_and_its_guide_page(site):
    cli = (site / "reference" / "cli" / "index.html").read_text()
    flags = _parser_flags()
    assert set(flags) == set(COMMANDS)
    for command, names in flags.items():
        guide = (site / "guide" / command / "index.html").read_text()
        for html in (_section(cli, f"rfca-{command}"), guide):
            tables = [t for t in re.findall(r"<table>.*?</table>", html, re.S) if "<th>flag</th>" in t]
            assert len(tables) == 1, command
            rows = re.findall(r"<tr>\s*<td><code>(.*?)</code></td>", tables[0])
            documented = [n.strip() for row in rows for n in row.split(",")]
            assert sorted(documented) == sorted(names), command


def _campaign_keys_accepted() -> dict[str, set[str]]:
    """The keys campaign.parse accepts, section by section: probed one by one."""
    base = dict(reference.MINIMAL_CAMPAIGN)
    accepted: dict[str, set[str]] = {}
    candidates = {"campaign": list(campaign.CAMPAIGN_KEYS)}
    for section, cls in campaign.SECTION_TYPES.items():
        candidates[section] = list(cls.__dataclass_fields__)
    for section, names in candidates.items():
        for name in names:
            data = ({"campaign": {**base, name: "\x00"}} if section == "campaign"
                    else {"campaign": base, section: {name: "\x00"}})
            try:
                campaign.parse(data)
            except rfca.errors.InputError as exc:
                if "one of the keys" in exc.allowed:
                    continue   # refused as a key, not for its value
            except (TypeError, ValueError):
                pass           # a key, its value refused further on
            accepted.setdefault(section, set()).add(name)
    return accepted


def test_every_campaign_key_is_in_the_reference_with_a_default_the_code_accepts(site):
    page = (site / "reference" / "campaign-file" / "index.html").read_text()
    keys = reference.campaign_keys()
    accepted = _campaign_keys_accepted()
    for section, names in accepted.items():
        rows = re.findall(r"<tr>\s*<td><code>(\w+)</code></td>", _section(page, section))
        assert sorted(rows) == sorted(names), section
    assert {(k.section, k.name) for k in keys} == {(s, n) for s, ns in accepted.items() for n in ns}
    for key in keys:
        assert key.type and key.allowed and key.default and key.description, key
        if key.section == "campaign" or key.default in ("required", "none"):
            continue
        shown = key.default.split(", quick:")[0].removeprefix("tiny: ")
        value = tomllib.loads(f"v = {shown}")["v"]
        campaign.parse({"campaign": dict(reference.MINIMAL_CAMPAIGN), key.section: {key.name: value}})


def test_descriptions_name_only_existing_keys():
    paths = {k.path for k in reference.campaign_keys()}
    assert set(reference.DESCRIPTIONS) <= paths


def test_the_measured_quantities_and_effects_are_generated(site):
    from rfca import effects, measured
    page = (site / "reference" / "measured-data" / "index.html").read_text()
    assert all(f"<code>{q}</code>" in page for q in measured.QUANTITIES)
    page = (site / "guide" / "effects" / "index.html").read_text()
    assert all(f"<code>{e.name}</code>" in page for e in effects.EFFECTS)


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *_):
        pass


def test_the_home_page_and_a_reference_page_open_in_headless_chromium(site, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is needed (scripts/test.sh installs it)"
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                             functools.partial(_Quiet, directory=str(site)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}/"
    errors: list[str] = []
    try:
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            for path, heading, shot in (("", "rfca", "home.png"),
                                        ("reference/campaign-file/", "Campaign file",
                                         "campaign-file.png")):
                page.goto(base + path, wait_until="networkidle")
                assert page.locator("h1").first.inner_text().strip().rstrip("¶") == heading
                page.screenshot(path=str(tmp_path / shot), full_page=True)
                assert (tmp_path / shot).stat().st_size > 30_000
            assert page.locator("td code", has_text="bond_modulus_MPa").count() == 1
            browser.close()
    finally:
        server.shutdown()
    assert not errors, errors
    print(f"screenshots: {tmp_path}")


def test_readme_is_a_short_front_door_one_click_from_every_command():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    for link in links:
        if not link.startswith("http"):
            assert (ROOT / link).exists(), link
    for command in COMMANDS:
        assert f"docs/guide/{command}.md" in links, command
    assert "docs/guide/paraview.md" in links


def test_the_changelog_names_the_running_version():
    top = re.search(r"^## (\d+\.\d+\.\d+)", (ROOT / "CHANGELOG.md").read_text(), re.M).group(1)
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    printed = subprocess.run([sys.executable, "-m", "rfca.cli", "--version"], cwd=ROOT,
                             capture_output=True, text=True).stdout.strip()
    assert top == project == rfca.__version__ and printed == f"rfca {top}"


def test_every_command_has_a_line_and_an_example_in_its_help():
    parser = build_parser()
    overview = parser.format_help()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, (line, example) in COMMANDS.items():
        assert name in overview and line.split()[0] in overview
        text = sub.choices[name].format_help()
        assert line.split(",")[0] in " ".join(text.split())
        assert f"example:\n  {example}" in text and example.startswith(f"rfca {name}")
        assert "\n" not in line


def test_no_file_tells_the_project_work_history():
    files = subprocess.run(["git", "ls-files", "--", *HISTORY_PATHS], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    found = [f for f in files if HISTORY.search(f)]
    for name in files:
        path = ROOT / name
        if not path.is_file() or path.suffix in (".png", ".gz", ".parquet", ".svg"):
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if HISTORY.search(line):
                found.append(f"{name}:{number}: {line.strip()}")
    assert not found, "\n".join(found)


def test_committed_records_name_no_path_of_the_machine_that_made_them():
    """Records and docs say DIR or a repository path, never where a run happened to live."""
    tracked = subprocess.run(["git", "ls-files", "docs", "campaigns", "README.md"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    machine = re.compile(r"(?<![\w.])/(?:work|tmp|root|home)/[\w.-]+")
    found = []
    for name in tracked:
        path = ROOT / name
        if path.suffix in {".json", ".csv", ".md", ".toml", ".txt", ".html"} and path.is_file():
            found += [f"{name}: {m}" for m in machine.findall(path.read_text(errors="replace"))]
    assert not found, found[:10]
