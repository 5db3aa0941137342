"""The batch table tells files of one name apart (session 10 T10-6c: `fleet/a/flight.mcap` and
`fleet/b/flight.mcap` were both `flight.mcap`): as many of their last folders as that takes."""

import shutil

from conftest import ROOT, run_here

from imucal.commands.batch import shown_names


def test_files_of_one_name_show_their_folders(tmp_path, monkeypatch):
    monkeypatch.setenv("COLUMNS", "120")
    for d in ("a", "b"):
        (tmp_path / "fleet" / d).mkdir(parents=True)
        shutil.copyfile(ROOT / "sample_logs" / "static.mcap", tmp_path / "fleet" / d / "st.mcap")
    monkeypatch.chdir(tmp_path)
    proc = run_here("batch", "drift", "fleet/a/st.mcap", "fleet/b/st.mcap", "--workers", "0")
    table = [ln for ln in proc.stdout.splitlines() if ln.startswith("│ sim")]
    assert len(table) == 2, proc.stdout
    assert "│ a/st.mcap " in table[0] and "│ b/st.mcap " in table[1], table


def test_shown_names():
    assert shown_names(["x/a/f.mcap", "x/b/f.mcap", "x/c/g.mcap"]) == {
        "x/a/f.mcap": "a/f.mcap", "x/b/f.mcap": "b/f.mcap", "x/c/g.mcap": "g.mcap"}
    assert shown_names(["p/a/f.mcap", "q/a/f.mcap"]) == {"p/a/f.mcap": "p/a/f.mcap",
                                                         "q/a/f.mcap": "q/a/f.mcap"}
    assert shown_names(["f.mcap"]) == {"f.mcap": "f.mcap"}
