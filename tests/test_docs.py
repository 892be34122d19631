"""The documentation says what holds now, and its links work.

* README.md is a user's guide of at most 300 lines.
* README.md and docs/**/*.md do not narrate development history (that is what git log is for):
  no numbered or ordinal work sessions, no "tried and not kept", no "previously" / "used to be" /
  "no longer", no figure chains such as "0.125 -> 0.119" or "went from 48.6 to 46.0".
* Every relative link and image in those files points at a file that exists (and at a heading
  that exists, for links with an #anchor).

Each checker is a plain function, and the tests at the end feed each one a bad sample to show
that it can fail. No build is needed.
"""
import re
import unicodedata
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
README_MAX_LINES = 300
# Written on other branches of the same change (the core's layering): linked to before they land.
# A link to one of these is checked like any other once the file exists.
LANDING_ELSEWHERE = {REPO / "docs" / "architecture.md"}

ORDINALS = ("first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|eleventh|twelfth|"
            "thirteenth|fourteenth|fifteenth|sixteenth|seventeenth|eighteenth|nineteenth|"
            "twentieth|thirtieth|twenty-\\w+|thirty-\\w+|\\d+(?:st|nd|rd|th)")
PERIOD = r"(?:work(?:ing)?[ -])?(?:sessions?|work periods?|periods? of work|sprints?)"

# (pattern, what it catches). Case-insensitive, matched against the text with line breaks
# folded into spaces, so a phrase split over two lines is still found.
HISTORY_PATTERNS = [
    (rf"\b(?:{ORDINALS}|last|previous|earlier|this|that|next|later|same) {PERIOD}\b",
     "an ordinal or relative work session"),
    (r"\b(?:sessions?|sprints?|work periods?) ?#?\d+\b", "a numbered work session"),
    (r"\bsince (?:the|this|that) (?:\w+ )?(?:session|change|fix|commit|rewrite|refactor\w*)\b",
     "'since the … session/change'"),
    (r"\b(?:before|after|until) (?:the|this|that) (?:\w+ )?(?:session|commit|rewrite|refactor\w*)\b",
     "'before/after the … session'"),
    (r"\b(?:before|after|until) (?:this|that) (?:change|fix)\b", "'before/after this change'"),
    (r"\btried(?:,)? (?:and|but) (?:not kept|removed|dropped|reverted|abandoned)\b", "'tried and not kept'"),
    (r"\bnot kept\b", "'not kept'"),
    (r"\b(?:was|were) tried\b", "'was tried'"),
    (r"\bpreviously\b", "'previously'"),
    (r"\bformerly\b", "'formerly'"),
    (r"\b(?:it|this|they|we|he|she) used to\b|\bused to be\b", "'used to'"),
    (r"\bno longer\b(?! than)", "'no longer'"),
    (r"\b(?:than|as) before\b(?!\s+(?:the|a|an|each|every|it|its|any|being|they|you)\b)",
     "'than before' / 'as before'"),
    (r"\(\s*(?:before|now|then|old|new|formerly)\s*\)", "a '(before)' / '(now)' label"),
    (r"\b(?:was|were)\b[^.;:]{0,60}?,[^.;:]{0,40}?\b(?:is|are)\s+now\b|\bis now\b[^.;]{0,40}?\binstead of\b",
     "'was X, now Y'"),
    (r"\d(?:[\d.,]*\d)?\s*(?:%|[a-zA-Zµ]{1,3})?\s*(?:→|->|-->|=>|⟶|⇒)\s*[-−]?\.?\d",
     "a number → number figure chain"),
    (r"\b(?:went|dropped|fell|rose|climbed|improved|worsened|grew|shrank|moved|came down|went up|went down)"
     r" from [-−]?\d", "'went from N to M'"),
    (r"\b(?:an?|the) (?:earlier|previous|older|old) (?:run|binary|VM|machine|measurement|figure)s?\b",
     "an earlier run / machine"),
    (r"\bin (?:an? )?earlier runs?\b", "an earlier run"),
]
_COMPILED = [(re.compile(p, re.IGNORECASE), why) for p, why in HISTORY_PATTERNS]


def history_findings(text):
    """[(line number, matched text, what it is)] for every history-narrating phrase in text."""
    # Fold line breaks so phrases wrapped over lines are found; keep a map back to line numbers.
    starts = [0]
    for m in re.finditer("\n", text):
        starts.append(m.end())
    flat = text.replace("\n", " ")
    found = []
    for rx, why in _COMPILED:
        for m in rx.finditer(flat):
            line = max(i for i, s in enumerate(starts) if s <= m.start()) + 1
            found.append((line, m.group(0), why))
    return sorted(found)


def too_long(text, limit=README_MAX_LINES):
    """The line count when text has more than limit lines, else None."""
    n = len(text.splitlines())
    return n if n > limit else None


_LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HTML_SRC = re.compile(r"<(?:img|a)\b[^>]*?\b(?:src|href)=\"([^\"]+)\"", re.IGNORECASE)
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)


def slug(heading):
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]|<[^>]+>", "", heading.strip()).lower()
    text = "".join(c for c in text if c in " -" or unicodedata.category(c)[0] in "LN")
    return text.replace(" ", "-")


def anchors(text):
    """Every heading anchor of a Markdown text (GitHub numbers repeats: x, x-1, x-2, ...)."""
    seen, out = {}, set()
    for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", _FENCE.sub("", text), re.MULTILINE):
        s = slug(m.group(1))
        n = seen.get(s, 0)
        out.add(s if n == 0 else f"{s}-{n}")
        seen[s] = n + 1
    return out


def broken_links(text, base, landing=frozenset()):
    """[(target, reason)] for relative links/images in text (a file in folder base) that are broken;
    files in landing may be missing (they are written elsewhere)."""
    body = _FENCE.sub("", text)
    targets = [m.group(1) for m in _LINK.finditer(body)] + [m.group(1) for m in _HTML_SRC.finditer(body)]
    bad = []
    for target in targets:
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):  # http:, https:, mailto:, ...
            continue
        path, _, anchor = target.partition("#")
        if path:
            file = (Path(base) / path).resolve()
            if not file.exists() and file not in landing:
                bad.append((target, "no such file"))
                continue
        else:
            file = None
        if anchor:
            if file is None:
                heads = anchors(text)
            elif file.suffix == ".md" and file.is_file():
                heads = anchors(file.read_text(encoding="utf-8"))
            else:
                continue
            if anchor.lower() not in heads:
                bad.append((target, "no such heading"))
    return bad


def doc_files():
    files = [README] + sorted((REPO / "docs").glob("**/*.md"))
    return [f for f in files if f.is_file()]


# -- the checks on the repository's own documentation ------------------------------------------

def test_readme_is_at_most_300_lines():
    n = too_long(README.read_text(encoding="utf-8"))
    assert n is None, f"README.md has {n} lines; at most {README_MAX_LINES} (move detail to docs/)"


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_docs_do_not_narrate_history(path):
    found = history_findings(path.read_text(encoding="utf-8"))
    assert not found, (f"{path.relative_to(REPO)} narrates development history (git log is for that); "
                       "say what holds now:\n" +
                       "\n".join(f"  line {line}: '{text}' ({why})" for line, text, why in found))


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_exist(path):
    bad = broken_links(path.read_text(encoding="utf-8"), path.parent, LANDING_ELSEWHERE)
    assert not bad, f"{path.relative_to(REPO)}: broken links: " + ", ".join(f"{t} ({why})" for t, why in bad)


def test_docs_exist():
    for name in ("method.md", "evaluation.md", "benchmarks.md", "reliability.md"):
        assert (REPO / "docs" / name).is_file(), f"docs/{name} is missing"


# -- each checker can fail ---------------------------------------------------------------------

HISTORY_SAMPLES = [
    "Measured in the nineteenth session on a quick VM.",
    "On the fifteenth\nsession's 2-core VM the run took 11 min.",
    "Session 12: the build got faster.",
    "since the 8th session the separation runs on its own thread",
    "Coupling the units' alpha was tried and not kept.",
    "CHOLMOD for the matrices (no gain; not kept).",
    "Bounds on beta were tried, and removed.",
    "The CLI previously printed two lines.",
    "It used to crash on empty files.",
    "The mesh reader no longer drops faces.",
    "surface 0.176 -> 0.134 %",
    "MeshMonk 448 / 460 ms → 403 / 412 ms",
    "the identity error went from 48.6 to 46.0 % of Glb's",
    "the fit is 10 % faster than before",
    "| plain pytest (before) | 6.5 min |",
    "The default was LSCM, the area-aware map is now the default.",
    "On an earlier VM the same fit took 1.3 s.",
    "before this change the jaw stayed closed",
]

ORDINARY_SAMPLES = [
    "Place the landmarks before the fit; the first round uses them.",
    "The landmarks are used to align the model, before any correspondences are searched.",
    "The tagline is no longer than 64 characters.",
    "Algorithm 1 runs in rounds: the first round factorises, later rounds reuse the factor.",
    "`native/include/tsplinemm/fit/` holds the pipeline; `S = B·P` is evaluated in numpy.",
    "jawOpen at 0, 0.2, ..., 1.0 is tried; the mean face scores 0.2 % of the eye distance.",
    "The session-scoped pytest fixture builds the model once.",
    "Weights run from 0 to 1.",
    "S(u) -> R^3 maps the domain to space.",
    "The scan is checked as before any other step.",
    "The method used to fit the baselines is the same; the data used to build it is ICT-FaceKit.",
    "A model file written by an older version of tsplinemm loads; a newer one says so.",
]


@pytest.mark.parametrize("sample", HISTORY_SAMPLES)
def test_history_checker_catches_history(sample):
    assert history_findings(sample), f"not caught: {sample!r}"


@pytest.mark.parametrize("sample", ORDINARY_SAMPLES)
def test_history_checker_leaves_ordinary_prose(sample):
    assert not history_findings(sample), f"ordinary prose flagged: {history_findings(sample)}"


def test_history_checker_gives_the_line():
    assert history_findings("line one\nline two\nin the third session it ran\n")[0][0] == 3


def test_line_limit_checker_can_fail():
    assert too_long("x\n" * 300) is None
    assert too_long("x\n" * 301) == 301


def test_link_checker_catches_missing_files_and_headings(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("# Alpha (α) section\n\ntext\n", encoding="utf-8")
    (tmp_path / "pic.png").write_bytes(b"\x89PNG")
    text = ("# Top\n[ok](docs/a.md) [ok](docs/a.md#alpha-α-section) ![ok](pic.png) [ok](#top) "
            "[web](https://example.org/x) <img src=\"pic.png\">\n"
            "[gone](docs/missing.md) ![gone](docs/images/none.png) [bad](docs/a.md#beta) [bad](#nowhere) "
            "<img src=\"nope.png\">\n```\n[in code](not/checked.md)\n```\n")
    assert sorted(t for t, _ in broken_links(text, tmp_path)) == sorted(
        ["docs/missing.md", "docs/images/none.png", "docs/a.md#beta", "#nowhere", "nope.png"])


def test_link_checker_allows_only_the_named_files_landing_elsewhere(tmp_path):
    text = "[arch](docs/architecture.md) [other](docs/other.md)\n"
    landing = {tmp_path / "docs" / "architecture.md"}
    assert [t for t, _ in broken_links(text, tmp_path, landing)] == ["docs/other.md"]
    assert sorted(t for t, _ in broken_links(text, tmp_path)) == ["docs/architecture.md", "docs/other.md"]
