"""Files: one module per file format stringfold writes, and the one atomic writer.

Computing ends at the other subpackages; everything that turns results into bytes (and
bytes back into results) is here. Exporters return bytes; :mod:`.atomic` puts them on disk.
"""
