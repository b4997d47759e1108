"""Readers and writers: one module per format, a registry by file extension, chunked readers."""
from .registry import atomic_output, detect_format, format_names, iter_chunks, read, write

__all__ = ["read", "write", "iter_chunks", "atomic_output", "detect_format", "format_names"]
