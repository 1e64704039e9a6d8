"""What measuring commands write: JSON with the environment, Markdown tables, PNG images."""
