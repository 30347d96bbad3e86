dse_add_tool(dse_replan dse-replan)
