"""The CSS cascade of SVG crease patterns: presentation attributes, then ``<style>`` rules
by specificity, then the ``style`` attribute; the properties the importer reads.
"""
from __future__ import annotations

import logging

import tinycss2
from cssselect import GenericTranslator, SelectorError, parse as css_parse

#: the warnings are the SVG importer's (its logger, as before the move)
log = logging.getLogger(__package__ + ".svg")

__all__ = ["Cascade", "INHERITED", "PROPS", "style_declarations"]

INHERITED = ("stroke", "stroke-opacity", "visibility", "color")
PROPS = INHERITED + ("opacity", "display")


def style_declarations(text: str | None) -> dict[str, str]:
    out: dict[str, str] = {}
    if not text:
        return out
    for decl in tinycss2.parse_blocks_contents(text, skip_whitespace=True, skip_comments=True):
        if decl.type == "declaration":
            out[decl.lower_name] = tinycss2.serialize(decl.value).strip()
    return out


class Cascade:
    """CSS properties of each element from ``<style>`` sheets."""

    def __init__(self, root, name: str):
        self.rules: dict[object, list[tuple[tuple, int, dict[str, str]]]] = {}
        order = 0
        for style in root.iter("style"):
            text = style.text or ""
            for rule in tinycss2.parse_stylesheet(text, skip_whitespace=True, skip_comments=True):
                if rule.type != "qualified-rule":
                    continue
                prelude = tinycss2.serialize(rule.prelude).strip()
                decls = style_declarations(tinycss2.serialize(rule.content))
                try:
                    selectors = css_parse(prelude)
                except SelectorError:
                    log.warning("%s:%s: ignored CSS selector %r", name, style.sourceline, prelude)
                    continue
                for sel in selectors:
                    xpath = GenericTranslator().selector_to_xpath(sel)
                    for el in root.xpath(xpath):
                        self.rules.setdefault(el, []).append((sel.specificity(), order, decls))
                    order += 1

    def props(self, el) -> dict[str, str]:
        out: dict[str, str] = {}
        for key in PROPS:  # presentation attributes: lowest precedence
            if el.get(key) is not None:
                out[key] = el.get(key).strip()
        for _, _, decls in sorted(self.rules.get(el, []), key=lambda r: (r[0], r[1])):
            out.update({k: v for k, v in decls.items() if k in PROPS})
        out.update({k: v for k, v in style_declarations(el.get("style")).items() if k in PROPS})
        return out
