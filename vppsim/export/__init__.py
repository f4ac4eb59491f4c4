"""vppsim.export: run data in other tools' formats (VTK XML for ParaView), written without heavy dependencies."""

from vppsim.export.vtk import SnapshotExportError, export_vtk, export_vtk_series

__all__ = ["SnapshotExportError", "export_vtk", "export_vtk_series"]
