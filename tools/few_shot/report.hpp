#pragma once
// The few-shot tables: every run's row (runs.csv) and, per cell (skill, demos), each method's excess
// MMD-FK over the floor across seeds and DSE's paired comparison with the better baseline.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <ostream>
#include <string>
#include <vector>

#include "dse/pipeline.hpp"

namespace few_shot {

struct Run {
  std::string skill;
  dse::Index demos = 0;
  int seed = 0;
  dse::FewShotMembers members;
  dse::FewShotResult result;
};

inline std::string fixed(double x, int digits) {
  if (!std::isfinite(x)) return "—";
  char out[48];
  std::snprintf(out, sizeof out, "%.*f", digits, x);
  return out;
}

inline double meanOf(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x;
  return v.empty() ? NAN : s / static_cast<double>(v.size());
}
inline double sdOf(const std::vector<double>& v) {
  if (v.size() < 2) return NAN;
  const double m = meanOf(v);
  double s = 0.0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}
inline std::string meanSd(const std::vector<double>& v, int digits) {
  return v.size() > 1 ? fixed(meanOf(v), digits) + " ± " + fixed(sdOf(v), digits) : fixed(meanOf(v), digits);
}

inline std::string runsCsvHeader() {
  return "skill,demos,seed,objective,method,mmd_fk,excess,p_value,roughness_ratio,path_error_m,start_offset_m,mse,"
         "search_cost,"
         "search_cost_fresh,best_start,evaluations,search_seconds,check_cost,check_cost_member,took_member,fold_size_"
         "ratio,held_out_cost,floor_mean,"
         "floor_sd,member_weight,base,fine_tune_steps,member_recipe,trained_recipe_score,weights\n";
}

inline std::string runsCsvRows(const Run& run) {
  const dse::FewShotResult& r = run.result;
  std::string rows;
  for (const dse::MethodResult* m : r.methods()) {
    std::string w;
    for (dse::Index i = 0; i < m->weights.size(); ++i)
      w += dse::formatMessage(i ? " " : "", m->members[static_cast<std::size_t>(i)], "=", m->weights[i]);
    const double member_weight =
        m->weights.size() == static_cast<dse::Index>(r.dse.members.size()) ? m->weights[m->weights.size() - 1] : NAN;
    rows += dse::formatMessage(
        run.skill, ",", run.demos, ",", run.seed, ",", dse::searchObjectiveName(r.objective), ",", m->name, ",",
        m->mmd_fk, ",", m->mmd_fk - r.floor.mean, ",", m->quality.p_value, ",", m->quality.roughness_ratio, ",",
        m->quality.path_error, ",", m->start_offset, ",", m->mse, ",", m->search_cost, ",", m->search_cost_fresh, ",",
        m->best_start, ",", m->evaluations, ",", m->search_seconds, ",", m->check_cost, ",", m->check_cost_member, ",",
        m->took_member ? 1 : 0, ",", m->fold_size_ratio, ",", m->held_out_cost, ",", r.floor.mean, ",", r.floor.sd, ",",
        member_weight, ",", run.members.base, ",", run.members.fine_tune_steps, ",",
        dse::fewShotMemberName(run.members.member), ",", run.members.trained_score, ",", w, "\n");
  }
  return rows;
}

// One cell's table row: each method's excess over the floor (mean ± sd over seeds, with the seeds
// rejected at 0.05), the bound, DSE against the better baseline (paired), DSE's member weight.
struct CellSummary {
  std::string row;
  double better_excess = NAN, dse_excess = NAN, bound_excess = NAN;
  dse::PairedComparison versus_better;
  double member_weight = NAN;
};

inline CellSummary summarizeCell(const std::vector<const Run*>& runs) {
  CellSummary cell;
  const dse::FewShotResult& first = runs.front()->result;
  const double floor = first.floor.mean;
  const auto scores = [&](auto pick) {
    std::vector<double> v;
    for (const Run* run : runs) v.push_back(pick(run->result).mmd_fk);
    return v;
  };
  const auto rejected = [&](auto pick) {
    int k = 0;
    for (const Run* run : runs) k += pick(run->result).quality.p_value <= 0.05;
    return k;
  };
  const auto excess = [&](const std::vector<double>& v) {
    std::vector<double> e;
    for (double x : v) e.push_back(x - floor);
    return e;
  };
  using R = const dse::FewShotResult&;
  const std::vector<double> vanilla = scores([](R r) -> const dse::MethodResult& { return r.vanilla; });
  const std::vector<double> trained = scores([](R r) -> const dse::MethodResult& { return r.trained; });
  const std::vector<double> tuned = scores([](R r) -> const dse::MethodResult& { return r.fine_tuned; });
  const std::vector<double> dse_scores = scores([](R r) -> const dse::MethodResult& { return r.dse; });
  const bool bound = first.has_bound;
  const std::vector<double> bound_scores =
      bound ? scores([](R r) -> const dse::MethodResult& { return r.bound; }) : std::vector<double>{};
  const bool trained_better = meanOf(trained) <= meanOf(tuned);
  const std::vector<double>& better = trained_better ? trained : tuned;
  cell.better_excess = meanOf(better) - floor;
  cell.dse_excess = meanOf(dse_scores) - floor;
  cell.bound_excess = bound ? meanOf(bound_scores) - floor : NAN;
  if (runs.size() >= 2) cell.versus_better = dse::comparePaired(dse_scores, better, floor);
  std::vector<double> w;
  for (const Run* run : runs) w.push_back(run->result.dse.weights[run->result.dse.weights.size() - 1]);
  cell.member_weight = meanOf(w);

  const auto col = [&](const std::vector<double>& v, int rej) {
    return meanSd(excess(v), 4) + (rej ? dse::formatMessage(" (", rej, " rej.)") : "");
  };
  using M = const dse::MethodResult&;
  const dse::PairedComparison& c = cell.versus_better;
  const std::string comparison =
      runs.size() < 2 ? "—"
                      : dse::formatMessage(fixed(100.0 * c.reduction, 0), " % [", fixed(100.0 * c.reduction_low, 0),
                                           ", ", fixed(100.0 * c.reduction_high, 0), "]; Δ ", fixed(c.difference, 4),
                                           " [", fixed(c.difference_low, 4), ", ", fixed(c.difference_high, 4),
                                           "]; sign ", c.a_lower, "/", c.b_lower, " p ", fixed(c.sign_p, 3));
  cell.row = dse::formatMessage(
      "| ", runs.front()->skill, " | ", runs.front()->demos, " | ", runs.size(), " | ",
      col(vanilla, rejected([](R r) -> M { return r.vanilla; })), " | ",
      col(trained, rejected([](R r) -> M { return r.trained; })), " | ",
      col(tuned, rejected([](R r) -> M { return r.fine_tuned; })), " | **",
      col(dse_scores, rejected([](R r) -> M { return r.dse; })), "** | ", bound ? meanSd(excess(bound_scores), 4) : "—",
      " | ", trained_better ? "trained" : "fine-tuned", ": ", comparison, " | ", fixed(cell.member_weight, 2), " | ",
      fixed(floor, 4), " ± ", fixed(first.floor.sd, 4), " |\n");
  return cell;
}

inline std::string cellTableHeader() {
  return "| skill | demos | seeds | vanilla | trained on the demos | fine-tuned | DSE | bound | DSE vs the better "
         "baseline: reduction of the excess [95 % CI]; paired Δ MMD-FK [95 % CI]; sign test | DSE's member weight | "
         "floor (mean ± sd of draws) |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
}

// A run's floor and every method's scores, as the log shows them.
inline void printRun(std::ostream& log, const Run& run, int floor_draws) {
  log << "  floor (" << floor_draws << " fresh sets): MMD-FK " << run.result.floor.mean << " ± " << run.result.floor.sd
      << "\n";
  for (const dse::MethodResult* method : run.result.methods())
    log << "  " << method->name << ": " << method->quality << ", MSE " << method->mse << ", start offset "
        << 1000 * method->start_offset << " mm\n";
}

// What the cell table shows, below it.
inline std::string resultsNote(int floor_draws, const std::string& objective, const std::string& member,
                               const std::string& corrector) {
  return dse::formatMessage(
      "\nExcess MMD^2_u-FK over the floor (a method's MMD-FK minus the floor's mean) of 50 rollouts against 50 "
      "held-out "
      "trajectories of the skill, mean ± sd over seeds (seeds rejected by the permutation test at 0.05). Rollouts "
      "start from the starts of an independent set of the skill; ",
      floor_draws, " such sets scored the same way are the floor's draws. DSE's search: ", objective,
      "; its few-shot member: ", member, "; scored rollouts' corrector: ", corrector,
      " (the searches sample without it)",
      ". The bound is DSE's members with weights searched against the reference itself.\n\n");
}

// The criteria over the cells: the bound's gain over the better baseline, how much of it
// DSE recovers, where DSE is significantly worse.
inline std::string criteria(const std::vector<CellSummary>& cells, const std::vector<std::string>& names) {
  std::string out;
  double recovered = 0.0;
  int counted = 0;
  for (std::size_t i = 0; i < cells.size(); ++i) {
    const CellSummary& c = cells[i];
    const double gain = c.better_excess - c.bound_excess;
    const bool qualifies = std::isfinite(gain) && c.better_excess > 0.0 && gain >= 0.1 * c.better_excess;
    const double recovery = qualifies ? (c.better_excess - c.dse_excess) / gain : NAN;
    if (qualifies) recovered += recovery, ++counted;
    const dse::PairedComparison& v = c.versus_better;
    out += dse::formatMessage(
        "| ", names[i], " | ", fixed(c.better_excess, 4), " | ", fixed(c.bound_excess, 4), " | ",
        fixed(c.dse_excess, 4), " | ", qualifies ? fixed(100.0 * gain / c.better_excess, 0) + " %" : "< 10 %", " | ",
        qualifies ? fixed(100.0 * recovery, 0) + " %" : "—", " | ",
        v.seeds >= 2 && v.difference_low > 0.0 ? "**worse**" : (v.significant() ? "better" : "n.s."), " |\n");
  }
  return "| cell | better baseline's excess | bound's excess | DSE's excess | bound's gain | DSE recovers | DSE vs "
         "better (95 % CI) |\n|---|---|---|---|---|---|---|\n" +
         out +
         dse::formatMessage("\nDSE recovers ", counted ? fixed(100.0 * recovered / counted, 0) + " %" : "—",
                            " of the bound's gain on average over the ", counted,
                            " cells where the bound is >= 10 % below the better baseline.\n");
}

}  // namespace few_shot
