"""Real image sets into the dataset format: a geometry table, SPICE kernels, FITS headers or PDS labels.

Each source module turns its input into a lazy stream of :class:`opnav.frame.Frame` (one image in memory at
a time) and a :class:`opnav.frame.DatasetInfo` for ``opnav.mcap_format.write_dataset``; the geometry
becomes the frames' truth, recorded as a reconstructed reference (``opnav.frame.truth_provenance``).
Bad input raises :class:`IngestError` naming the file, the frame and what is missing.

This package reads files (tables, kernels, headers, labels) and belongs at the edge of the library,
like ``opnav.mcap_format``; the algorithms never call it.
"""

from opnav._lazy import attach

__all__, __getattr__, __dir__ = attach(__name__, {
    "opnav.ingest.common": ["FrameGeometry", "IngestError", "ingest_info", "make_frame"],
    "opnav.ingest.table": ["count_rows", "table_frames"],
    "opnav.ingest.spice": ["SpiceOptions", "spice_frames"],
    "opnav.ingest.fits": ["fits_frames"],
    "opnav.ingest.pds": ["pds_frames"],
})
