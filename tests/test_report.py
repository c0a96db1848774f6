"""The index page (``templates/index.html.j2``) and the Markdown it shows (mistune)."""

from __future__ import annotations

import json
import re

import pandas as pd

from dppt.io import REPO_ROOT
from dppt.reproduce.report import markdown_html, write_index

#: the index's sections, in order
SECTIONS = ("The paper's claims, reproduced?", "Agreement with the paper, cell by cell",
            "Verification against the reference",
            "In which regime does the paper's claim hold?",
            "Table I: simulated reaching, deterministic policies",
            "Behind Table I's gap: what makes the behaviour layer good for policy search?",
            "Table II: robot tasks, deterministic policies", "Which layer limits Table II?",
            "Data efficiency: attempts to the paper's score on the whole region",
            "Model draws: how far Table II's cells move with the layers' training draws",
            "Fig. 6 and Fig. 7: learning curves",
            "Fig. 8: feature points with known (top) and unknown (bottom) distractors",
            "Perception super-layer", "Behaviour super-layer", "Stages and provenance",
            "Other runs on this machine")


def test_the_committed_index_shows_every_section_table_and_figure(tmp_path):
    results, reports = REPO_ROOT / "results", tmp_path / "reports"
    run = json.loads((REPO_ROOT / "reports" / "provenance.json").read_text())
    page = write_index(results, reports, run, runs=tmp_path / "runs").read_text()
    headings = re.findall(r"<h[23]>([^<]*)</h[23]>", page)
    assert [h for h in headings if h in SECTIONS] == list(SECTIONS)
    assert "not available" not in page and "<table" in page
    # claims, paper agreement, verification, Table I, the behaviour study, Table II, diagnosis,
    # efficiency, perception, behaviour, stages
    assert page.count("<table") == 11
    assert "<td>Table I</td>" in page and "agrees with the paper" in page
    shown = {(reports / src).resolve() for src in re.findall(r'<img src="([^"]+)"', page)}
    assert shown == {p.resolve() for p in results.glob("*/*.png")}
    assert f"<code>{run['git_commit']}</code>" in page


def test_the_index_escapes_what_it_reads(tmp_path):
    results, reports = tmp_path / "results", tmp_path / "reports"
    results.mkdir()
    claim = {"claim": "<script>alert(1)</script>", "verdict": "in some regimes",
             "regime": "a & b", "evidence": "results/reaching/table1.csv#L2; results/x<y>.csv"}
    pd.DataFrame([claim]).to_csv(results / "claims.csv", index=False)
    (results / "verification.json").write_text(json.dumps(
        {"outputs": {"<u>t</u>": {"agreed": 1, "total": 1, "passes": True}}, "agrees": True,
         "reference": {"source": "<i>ref</i>"}}))
    (results / "draws").mkdir()
    (results / "draws" / "reading.md").write_text(
        "# The title\n\n- **bold** <img src=x onerror=alert(1)>\n")
    run = {"profile": "<p>", "skipped": {"behavior": "<i>no</i>"}, "machine": {"cpus": 2}}
    page = write_index(results, reports, run, runs=tmp_path / "runs").read_text()
    assert "<script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "<td>a &amp; b</td>" in page and 'class="verdict in-some-regimes"' in page
    assert '<a href="../results/reaching/table1.csv#L2">results/reaching/table1.csv#L2</a>' \
        '<br><a href="../results/x&lt;y&gt;.csv">results/x&lt;y&gt;.csv</a>' in page
    assert "<td>&lt;u&gt;t&lt;/u&gt;</td>" in page and "&lt;i&gt;ref&lt;/i&gt;" in page
    assert "<b>&lt;p&gt;</b>" in page
    assert "Trajectory VAE: reconstructions not available: &lt;i&gt;no&lt;/i&gt;." in page
    stages = page[page.index("Stages and provenance"):]
    assert "<td>&lt;i&gt;no&lt;/i&gt;</td>" in stages and "<i>no</i>" not in stages
    assert "<li><strong>bold</strong> &lt;img src=x" in page and "The title" not in page
    assert "<img src=x" not in page


def test_markdown_renders_emphasis_links_and_tables_by_mistune():
    page = markdown_html("# Title\n\n*em*, **bold**, `code` and [a link](x.html#L2)\n\n"
                         "| a | b |\n|---|---|\n| 1 | 2 |\n")
    assert "<h3>Title</h3>" in page  # a reading's headings sit below the page's h2
    assert "<em>em</em>, <strong>bold</strong>, <code>code</code>" in page
    assert '<a href="x.html#L2">a link</a>' in page
    assert "<table>" in page and "<th>a</th>" in page and "<td>2</td>" in page
    assert markdown_html("<b>x</b> & y") == "<p>&lt;b&gt;x&lt;/b&gt; &amp; y</p>\n"
