"""The opnav MCAP dataset format (``opnav.v1``): schemas, atomic writer, streaming reader.

Format description: ``datasets/README.md``; custom schemas: ``datasets/opnav/v1/opnav.proto``.
"""

from opnav.mcap_format.errors import DatasetError, DatasetWarning, SkippedFrame
from opnav.mcap_format.reader import DatasetReader
from opnav.mcap_format.writer import DatasetWriter, frame_messages, metadata_records, write_dataset

__all__ = [
    "DatasetError",
    "DatasetReader",
    "DatasetWarning",
    "DatasetWriter",
    "SkippedFrame",
    "frame_messages",
    "metadata_records",
    "write_dataset",
]
