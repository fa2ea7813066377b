"""Learning sessions: what a real machine's logs taught, kept across runs.

Domain logic, not a file format: the session's state and history, the stability guard
of the controller it writes, and its recovery and locking (``cmmsd.io`` holds the
formats and the atomic files it uses)."""

from .session import (RECONFIGURABLE, NoChangeToAcceptError, Session, SessionError,
                      SessionSettings, SettingsDifferError, accept_refused_change, describe,
                      has_state, ingest, open_session, pending_change,
                      parameter_unit, read_schema_document, reconfigure, reset_session, save,
                      write_parameters)

__all__ = ["RECONFIGURABLE", "NoChangeToAcceptError", "Session", "SessionError",
           "SessionSettings", "SettingsDifferError", "accept_refused_change", "describe",
           "has_state", "ingest", "open_session", "pending_change",
           "parameter_unit", "read_schema_document", "reconfigure", "reset_session", "save",
           "write_parameters"]
