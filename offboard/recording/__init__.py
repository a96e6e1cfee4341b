"""Flight logs: the MCAP recorder (writer thread, crash safety), the reader and salvage.

Boundary package: besides the CLI, the only code that writes log files.
"""

from offboard.recording.recorder import Recorder, default_log_path, host_info
from offboard.recording.topics import TOPICS

__all__ = ["TOPICS", "Recorder", "default_log_path", "host_info"]
