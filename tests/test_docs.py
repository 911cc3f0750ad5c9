"""The docs' generated parts (every project-file key, every output column, the IMU grades) match the
code they are generated from: `python -m vanpos.docgen` rewrites them."""

from pathlib import Path

from vanpos import docgen
from vanpos.project_keys import KEY_DOCS

DOCS = Path(__file__).parents[1] / "docs"


def test_the_generated_docs_are_up_to_date():
    stale, missing = docgen.update(DOCS, check=True)
    assert not stale and not missing, f"run `python -m vanpos.docgen`: stale {stale}, missing {missing}"


def test_every_key_the_loaders_accept_is_explained_and_no_other():
    accepted = {f"{table}.{key}" for table, key in docgen.project_schema()}
    assert accepted - set(KEY_DOCS) == set(), "keys without an explanation in vanpos/project_keys.py"
    assert set(KEY_DOCS) - accepted == set(), "explanations of keys the loaders do not accept"
    assert len(accepted) >= 142  # the coverage files took every branch of the loaders (142 keys when written)


def test_the_recorded_schema_is_the_loaders_own():
    schema = docgen.project_schema()
    assert schema[("filter", "gate_probability")]["default"] == 0.9999
    assert schema[("gnss", "format")]["choices"] == ("rtklib", "nmea", "kfgins", "table")
    assert schema[("imu", "file")]["required"] is True
    assert schema[("odometer", "sd_mps")]["exclusive"] is True
