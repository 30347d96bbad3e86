dse_add_tool(dse_fewshot dse-fewshot)
