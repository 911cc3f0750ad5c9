"""File formats, one module each: read and write at the boundary, canonical containers inside."""
