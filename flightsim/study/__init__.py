"""Study outputs: everything that reads run folders (figures, comparison, replay exports, campaigns)."""
