"""jaxtalk: image-based talking heads in JAX."""
