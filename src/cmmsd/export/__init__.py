"""The learned controller as code for a machine: C99 and IEC 61131-3 Structured Text,
generated from a learning session or a scenario, and checked in the loop against the
simulator (:mod:`cmmsd.export.sil`)."""

from .spec import (CascadeExport, ControllerExport, ExportError, export_from_paper_scenario,
                   export_from_session)

__all__ = ["CascadeExport", "ControllerExport", "ExportError", "export_from_paper_scenario",
           "export_from_session"]
