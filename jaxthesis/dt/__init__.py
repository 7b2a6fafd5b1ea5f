"""Chapter 2: the decision-transformer family, its prompts, training and zero-shot evaluation."""
