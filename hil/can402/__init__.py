"""Emulated CANopen CiA 402 servo drives on python-can, and the stations' drive client.

Station side: `DriveClient`. Drive side: `EmulatedDrive` (one drive on a bus) or `DriveHost` (several
nodes behind one Bus + Notifier) hosting `Cia402Drive` nodes. `EDS_PATH` is the drive's EDS file.
"""

from hil.can402.client import DriveClient, DriveError, Emcy, Feedback
from hil.can402.drive import Cia402Drive
from hil.can402.host import DriveHost, EmulatedDrive
from hil.can402.objects import EDS_PATH
from hil.can402.protocol import EmcyCode, NmtCommand, NmtState, SdoAbort, SdoAbortCode, State402

__all__ = [
    "EDS_PATH",
    "Cia402Drive",
    "DriveClient",
    "DriveError",
    "DriveHost",
    "Emcy",
    "EmcyCode",
    "EmulatedDrive",
    "Feedback",
    "NmtCommand",
    "NmtState",
    "SdoAbort",
    "SdoAbortCode",
    "State402",
]
