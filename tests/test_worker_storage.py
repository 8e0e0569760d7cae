"""How the worker reads a stored trial and keeps its result: in place where it can, the series compressed apart."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import estimation
from sessions.bundles import bundle_files, import_path, materialize
from sessions.models import EstimationRun, Trial
from sessions.models.runs import SERIES_BLOCKS
from sessions.tasks import process_trial


@pytest.fixture()
def stored_trial(clinic_world, trial_bundle, settings, tmp_path) -> Trial:
    # Storage of its own: a rolled-back test leaves its files, and a later trial 1 would clash with them.
    settings.MEDIA_ROOT = str(tmp_path / "media")
    trial = import_path(clinic_world["session_a"], trial_bundle, machine=clinic_world["machine_a"])
    trial.queue()
    return trial


def test_it_reads_a_bundle_in_local_storage_where_it_lies(stored_trial, tmp_path: Path) -> None:
    files = bundle_files(stored_trial)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    folder = materialize(stored_trial, scratch, files)
    assert folder == Path(files[0].file.path).parent and not any(scratch.iterdir())  # nothing copied
    assert estimation.load_bundle(folder).trial.leg == stored_trial.leg


def test_it_copies_a_bundle_whose_stored_names_are_not_its_own(stored_trial, tmp_path: Path) -> None:
    """Storage renames a file on a name clash: the folder is then no bundle, so the files are copied."""
    files = bundle_files(stored_trial)
    renamed = files[0]
    old = Path(renamed.file.path)
    new = old.with_name(f"{old.stem}_x1{old.suffix}")
    old.rename(new)
    renamed.file.name = str(Path(renamed.file.name).with_name(new.name))
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    folder = materialize(stored_trial, scratch, files)
    assert folder == scratch and (scratch / renamed.name).read_bytes() == new.read_bytes()


def test_it_stores_the_series_compressed_apart_and_serves_the_whole_document(stored_trial, trial_bundle) -> None:
    assert process_trial(stored_trial.pk) == "done"
    stored_trial.refresh_from_db()
    run = stored_trial.current_run
    assert not set(SERIES_BLOCKS) & set(run.result)  # what lists and summaries read stays small
    document = run.document()
    expected = estimation.run_trial(trial_bundle, machine=stored_trial.machine.as_estimation_machine())
    assert json.dumps(document, sort_keys=True) == json.dumps(expected, sort_keys=True)  # the same numbers
    blocks = json.dumps({k: document[k] for k in SERIES_BLOCKS})
    assert len(run.series) < 0.5 * len(blocks)


def test_a_run_stored_before_the_split_serves_its_document_as_it_was() -> None:
    """Regression: runs from before ``series`` hold their whole document in ``result``."""
    whole = {"format": "aclpress-result/1", "displacement": {"time_s": [0.0]}, "reps": {"estimated": 3}}
    assert EstimationRun(result=whole, series=None).document() == whole
