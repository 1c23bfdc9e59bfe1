"""HTML reports: self-contained files (images embedded, no network fetches)."""
