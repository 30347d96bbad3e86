dse_add_tool(dse_fewshot dse-fewshot)
dse_use_view_template(dse_fewshot)
