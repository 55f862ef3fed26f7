"""Chapter-only computations of the book (studies, tables, calibration); not part of the tpf package."""
