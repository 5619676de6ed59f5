from html.parser import HTMLParser

from risefly.report.html import table_html, write_report
from risefly.studies.results import Cell, FigureResult, ResultTable, StudyResult

HOSTILE = "<script>alert('x')</script> & \"q\""


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags, self.cells, self.text = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "td" and "data-row" in dict(attrs):
            self.cells.append(dict(attrs))

    def handle_data(self, data):
        self.text.append(data)


def _results():
    table = ResultTable("7.2", HOSTILE, [Cell("7.2", HOSTILE, "robust", 1.0, 2.0, reason=HOSTILE)])
    study = StudyResult("7.2-runs", "7", HOSTILE, HOSTILE, figures=[FigureResult("7.1", "figures/a.png", HOSTILE)])
    study.tables = [table]
    return [study], table


def test_report_escapes_every_study_value(tmp_path):
    results, _ = _results()
    write_report(tmp_path, results, {"complete": True, "note": HOSTILE, "machine": HOSTILE})
    page = _Page()
    page.feed((tmp_path / "index.html").read_text(encoding="utf-8"))
    assert "script" not in page.tags  # text, never markup
    assert page.cells[0]["data-row"] == HOSTILE  # attributes read back to the original string
    text = "".join(page.text)
    assert text.count(HOSTILE) >= 6  # title, description, table title, row, reason, caption, note, machine


def test_table_html_marks_a_cell_beyond_10_percent_with_its_numbered_reason():
    _, table = _results()
    page = _Page()
    page.feed(table_html(table))
    assert "sup" in page.tags and "ol" in page.tags
    assert "[1]" in "".join(page.text) and "+100.0 %" in "".join(page.text)
