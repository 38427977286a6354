"""MkDocs hooks: generate the scenario reference from the schema before each build."""

from pathlib import Path


def on_pre_build(config):
    from bsrtrack._reference import scenario_reference
    out = Path(config["docs_dir"]) / "reference" / "scenario.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    text = scenario_reference() + "\n"
    if not out.exists() or out.read_text(encoding="utf-8") != text:  # no rebuild loop on serve
        out.write_text(text, encoding="utf-8")
