"""vppsim.store: the run.nc and snapshots.nc schemas, atomic netCDF I/O and the results directory (no analysis, no plotting)."""

from vppsim.store.catalog import RunEntry, find_run_directories, read_spec, scan_runs, spec_differences
from vppsim.store.dataset import DatasetSchemaError, dataset_to_result, result_to_dataset
from vppsim.store.runs import (
    RunDirectoryError,
    RunState,
    RunWriter,
    find_finished_run,
    run_directory,
    run_id,
    run_state,
    write_netcdf_atomic,
)
from vppsim.store.snapshots import SNAPSHOT_FILE, dataset_to_snapshots, snapshots_to_dataset

__all__ = [
    "DatasetSchemaError",
    "RunDirectoryError",
    "RunEntry",
    "RunState",
    "RunWriter",
    "SNAPSHOT_FILE",
    "dataset_to_result",
    "dataset_to_snapshots",
    "find_finished_run",
    "find_run_directories",
    "read_spec",
    "result_to_dataset",
    "run_directory",
    "run_id",
    "run_state",
    "scan_runs",
    "snapshots_to_dataset",
    "spec_differences",
    "write_netcdf_atomic",
]
