"""File formats: readers turn files into validated streams, writers turn solutions into files."""
